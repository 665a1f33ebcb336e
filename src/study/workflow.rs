//! A participant's study as a pure state machine: what `lams study run` does next, given what
//! the files say and what the experimenter, the trial or the questionnaire answered. It reads
//! no file and draws nothing: each [`Input`] gives the steps ([`Step`]) its driver performs in
//! order (`runtime::study` on a terminal; the tests here with none), and the steps that ask
//! something (read the files, show the study screen, run a trial, ask the questionnaire) are
//! answered with the next input.
//!
//! The study's round: read the files; if a task's questionnaire is due, ask it; else show the
//! study screen (a real arm is brought home there while the experimenter holds h), where the
//! experimenter starts the next trial, repeats the last one, skips the next one or pauses;
//! after every act on the files, read them again. Repeat and skip are confirmed on the screen;
//! the last of them may be undone until the next trial starts (an undo is another line
//! appended, nothing is rewritten). Nothing is kept between rounds but whether the screens are
//! blind and that undo: a quit, a crash or a power cut loses at most the trial in progress.
//!
//! With the pre-flight check ([`Workflow::with_preflight`], as `lams study run` runs it), the
//! first trial of a run does not start until the checks pass (`study::preflight`): the study
//! screen shows the checklist, Start checks again and starts once every check passes, and only
//! the experimenter's confirmed override starts it while one fails. Every check and the
//! override are logged. A resume checks again.

use super::preflight::Checklist;
use super::runner::Next;
use super::schedule::{ScheduledTrial, TrialStatus};
use crate::core::questionnaire::Label;
use std::path::PathBuf;

/// What the experimenter decided on the study screen.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decision {
    /// Run the next trial.
    Start,
    /// Run the last settled trial again (its log is kept and marked repeated).
    RepeatLast,
    /// Skip the next trial, for this reason.
    Skip(String),
    /// Undo the last repeat or skip (the screen's [`Undo`]).
    Undo,
    /// Stop here; the same command resumes.
    Pause,
    /// Start the next trial although a pre-flight check failed (the experimenter confirmed it;
    /// it is logged).
    Override,
}

/// The experimenter's last repeat or skip, which the study screen offers to undo until the
/// next trial starts.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Undo {
    /// `trial` was marked repeated (it is the next trial now).
    Repeat { trial: ScheduledTrial },
    /// `trial` was skipped.
    Skip { trial: ScheduledTrial },
}

/// The act behind an [`Undo`], before the files are read again.
#[derive(Debug, Clone, PartialEq)]
enum Act {
    /// The last settled trial was marked repeated: the next trial is that one.
    Repeated,
    Skipped(ScheduledTrial),
}

/// What the workflow is told.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// What the files say (the answer to [`Step::ReadFiles`]): every trial's status and what
    /// comes next.
    Read {
        status: Vec<TrialStatus>,
        next: Next,
    },
    /// The experimenter's decision on the study screen, and whether the screen was blind then.
    Decided { decision: Decision, blind: bool },
    /// The trial ended; `quit` when the experimenter quit it instead (it runs again when the
    /// study resumes).
    TrialEnded { quit: bool },
    /// The questionnaire was answered to its end (`complete`), or broken off (its answers so
    /// far are kept, and it is asked again when the study resumes).
    QuestionnaireEnded { complete: bool },
    /// Go on with a paused study: as running the same command again.
    Resume,
    /// The pre-flight's checks (the answer to [`Step::PreFlight`]).
    Checked(Checklist),
}

/// Why the study stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The experimenter paused on the study screen, with `settled` of `total` trials settled.
    Paused { settled: usize, total: usize },
    /// The experimenter quit trial `number`.
    QuitTrial { number: usize },
    /// The questionnaire was broken off.
    QuestionnaireBrokenOff,
}

/// What the driver does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Read the participant's files; answer with [`Input::Read`].
    ReadFiles,
    /// Show the study screen over `status`, blind or not, until the experimenter decides;
    /// answer with [`Input::Decided`]. With `home`, the arm is a real one and `home` the trial
    /// whose start pose it is brought to while h is held.
    ShowScreen {
        status: Vec<TrialStatus>,
        blind: bool,
        home: Option<ScheduledTrial>,
        /// The pre-flight's checks, until the run's first trial starts.
        checklist: Option<Checklist>,
        /// The last repeat or skip, which the screen may undo.
        undo: Option<Undo>,
    },
    /// Check what the study depends on before `trial`, the run's first; answer with
    /// [`Input::Checked`].
    PreFlight { trial: ScheduledTrial },
    /// Append the pre-flight's checks before trial `trial` (its number) to the participant's
    /// pre-flight file, `overridden` when the experimenter started despite a failed check.
    LogPreflight {
        trial: usize,
        checklist: Checklist,
        overridden: bool,
    },
    /// Ask `task`'s questionnaire; answer with [`Input::QuestionnaireEnded`].
    AskQuestionnaire { task: String, labels: Vec<Label> },
    /// Append a `trial-repeated` mark to the log of an earlier run of the next trial that never
    /// ended: it runs again.
    MarkInterrupted { file: PathBuf },
    /// Append a `trial-repeated` mark to the log of the last settled trial (the experimenter's
    /// repeat): it runs next.
    MarkLastRepeated,
    /// Write the log of a skipped trial, with the reason.
    Skip {
        trial: ScheduledTrial,
        reason: String,
    },
    /// Append the undo of the last repeat or skip to its log.
    Undo(Undo),
    /// Run the trial, blind or not; answer with [`Input::TrialEnded`].
    RunTrial { trial: ScheduledTrial, blind: bool },
    /// Stop the study here; the same command resumes it.
    Quit(Stop),
}

/// Where the study stands.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    /// Waiting for what the files say.
    Reading,
    /// The study screen is up (and a real arm may be brought home); `next` is what Start
    /// does, a trial or nothing (the study is complete); `settled` of the schedule's `total`
    /// trials are settled.
    Choosing {
        next: Next,
        settled: usize,
        total: usize,
    },
    /// The pre-flight's checks run before `next`, a trial.
    Checking {
        status: Vec<TrialStatus>,
        next: Next,
    },
    /// A trial runs.
    Running { trial: ScheduledTrial },
    /// The participant answers a task's questionnaire.
    Questionnaire { task: String },
    /// Stopped; [`Input::Resume`] goes on.
    Paused,
}

/// The study's workflow: its state, and what it keeps between rounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Workflow {
    state: State,
    /// The method names are hidden on the screens.
    blind: bool,
    /// The arm stays where a trial left it, so the study screen brings it home.
    real_arm: bool,
    /// A run's first trial waits for the pre-flight check.
    preflight: bool,
    /// The pre-flight is behind this run (passed or overridden, and a trial started), or off.
    cleared: bool,
    /// The latest pre-flight's checks, while not cleared.
    checklist: Option<Checklist>,
    /// Start was pressed on a failed checklist: start once the checks run again and pass.
    start_when_passed: bool,
    /// The last repeat or skip, undoable until a trial starts.
    last_act: Option<Act>,
    /// What the screen offers to undo (the last act, with its trial).
    undo: Option<Undo>,
}

impl Workflow {
    /// A study starting (or resuming: the files say where), its screens `blind` or not, on a
    /// real arm or the simulated one. Returns the first steps too.
    pub fn new(blind: bool, real_arm: bool) -> (Workflow, Vec<Step>) {
        let w = Workflow {
            state: State::Reading,
            blind,
            real_arm,
            preflight: false,
            cleared: true,
            checklist: None,
            start_when_passed: false,
            last_act: None,
            undo: None,
        };
        (w, vec![Step::ReadFiles])
    }

    /// The same workflow with the pre-flight check before the first trial of each run.
    pub fn with_preflight(mut self) -> Workflow {
        self.preflight = true;
        self.cleared = false;
        self
    }

    /// The latest pre-flight's checks, while the run's first trial has not started.
    pub fn checklist(&self) -> Option<&Checklist> {
        self.checklist.as_ref()
    }

    /// The study screen over `status`, with `next` on Start.
    fn choose(&mut self, status: Vec<TrialStatus>, next: Next) -> Vec<Step> {
        let home = match &next {
            Next::Trial { trial, .. } if self.real_arm => Some(trial.clone()),
            _ => None,
        };
        // The repeated trial is the next one now.
        self.undo = match (self.last_act.take(), &next) {
            (Some(Act::Repeated), Next::Trial { trial, .. }) => Some(Undo::Repeat {
                trial: trial.clone(),
            }),
            (Some(Act::Skipped(trial)), _) => Some(Undo::Skip { trial }),
            (None, _) => self.undo.take(),
            (Some(Act::Repeated), _) => None,
        };
        self.state = State::Choosing {
            next,
            settled: status.iter().filter(|s| s.is_settled()).count(),
            total: status.len(),
        };
        vec![Step::ShowScreen {
            status,
            blind: self.blind,
            home,
            checklist: self.checklist.clone(),
            undo: self.undo.clone(),
        }]
    }

    /// Runs the trial of `next` (marking an interrupted earlier run first); the pre-flight is
    /// behind this run then.
    fn start(&mut self, next: Next, mut steps: Vec<Step>) -> Vec<Step> {
        let Next::Trial {
            trial, interrupted, ..
        } = next
        else {
            return self.reread(steps);
        };
        self.cleared = true;
        self.checklist = None;
        self.start_when_passed = false;
        // A trial started: the last repeat or skip stands.
        self.undo = None;
        steps.extend(interrupted.map(|file| Step::MarkInterrupted { file }));
        steps.push(Step::RunTrial {
            trial: trial.clone(),
            blind: self.blind,
        });
        self.state = State::Running { trial };
        steps
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    /// Whether the screens are blind now.
    pub fn blind(&self) -> bool {
        self.blind
    }

    /// Reads the files again.
    fn reread(&mut self, mut steps: Vec<Step>) -> Vec<Step> {
        self.state = State::Reading;
        steps.push(Step::ReadFiles);
        steps
    }

    fn stop(&mut self, why: Stop) -> Vec<Step> {
        self.state = State::Paused;
        vec![Step::Quit(why)]
    }

    /// The steps `input` calls for. An input the state does not wait for changes nothing and
    /// calls for none.
    pub fn handle(&mut self, input: Input) -> Vec<Step> {
        let state = std::mem::replace(&mut self.state, State::Reading);
        match (state, input) {
            (State::Reading, Input::Read { status, next }) => match next {
                Next::Questionnaire { task, labels } => {
                    // The study moved on: the last repeat or skip stands.
                    self.last_act = None;
                    self.undo = None;
                    self.state = State::Questionnaire { task: task.clone() };
                    vec![Step::AskQuestionnaire { task, labels }]
                }
                Next::Trial { ref trial, .. } if !self.cleared => {
                    let trial = trial.clone();
                    self.state = State::Checking { status, next };
                    vec![Step::PreFlight { trial }]
                }
                next => self.choose(status, next),
            },
            (State::Checking { status, next }, Input::Checked(checklist)) => {
                let number = match &next {
                    Next::Trial { trial, .. } => trial.number,
                    _ => 0,
                };
                let passed = checklist.passed();
                let mut steps = vec![Step::LogPreflight {
                    trial: number,
                    checklist: checklist.clone(),
                    overridden: false,
                }];
                self.checklist = Some(checklist);
                if passed && std::mem::take(&mut self.start_when_passed) {
                    self.start(next, steps)
                } else {
                    self.start_when_passed = false;
                    steps.extend(self.choose(status, next));
                    steps
                }
            }
            (
                State::Choosing {
                    next,
                    settled,
                    total,
                },
                Input::Decided { decision, blind },
            ) => {
                self.blind = blind;
                match (decision, next) {
                    (Decision::Pause, _) => self.stop(Stop::Paused { settled, total }),
                    (Decision::RepeatLast, _) => {
                        self.last_act = Some(Act::Repeated);
                        self.undo = None;
                        self.reread(vec![Step::MarkLastRepeated])
                    }
                    (Decision::Skip(reason), Next::Trial { trial, .. }) => {
                        self.last_act = Some(Act::Skipped(trial.clone()));
                        self.undo = None;
                        self.reread(vec![Step::Skip { trial, reason }])
                    }
                    (Decision::Undo, _) => match self.undo.take() {
                        Some(undo) => self.reread(vec![Step::Undo(undo)]),
                        None => self.reread(Vec::new()),
                    },
                    // A failed check: Start checks again, and starts once they pass.
                    (Decision::Start, Next::Trial { .. })
                        if self.checklist.as_ref().is_some_and(|c| !c.passed()) =>
                    {
                        self.start_when_passed = true;
                        self.reread(Vec::new())
                    }
                    (Decision::Override, next @ Next::Trial { .. }) => {
                        let steps = match (&next, self.checklist.take()) {
                            (Next::Trial { trial, .. }, Some(checklist)) if !checklist.passed() => {
                                vec![Step::LogPreflight {
                                    trial: trial.number,
                                    checklist,
                                    overridden: true,
                                }]
                            }
                            _ => Vec::new(),
                        };
                        self.start(next, steps)
                    }
                    (Decision::Start, next @ Next::Trial { .. }) => self.start(next, Vec::new()),
                    // Nothing to start or skip: the screen again.
                    (Decision::Start | Decision::Override | Decision::Skip(_), _) => {
                        self.reread(Vec::new())
                    }
                }
            }
            (State::Running { trial }, Input::TrialEnded { quit }) => {
                if quit {
                    self.stop(Stop::QuitTrial {
                        number: trial.number,
                    })
                } else {
                    self.reread(Vec::new())
                }
            }
            (State::Questionnaire { .. }, Input::QuestionnaireEnded { complete }) => {
                if complete {
                    self.reread(Vec::new())
                } else {
                    self.stop(Stop::QuestionnaireBrokenOff)
                }
            }
            (State::Paused, Input::Resume) => {
                // A resume is a new run: checked again.
                self.cleared = !self.preflight;
                self.checklist = None;
                self.start_when_passed = false;
                self.reread(Vec::new())
            }
            (state, _) => {
                self.state = state;
                Vec::new()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::methods::Method;
    use crate::study::plan::plan;
    use crate::study::schedule::{StudyTask, schedule};

    /// P01's three trials of one task (three methods, one trial each).
    fn trials() -> Vec<ScheduledTrial> {
        let rows = plan(&[Method::Lams, Method::StaticLlm, Method::Heuristic], 3, 1);
        let tasks = [StudyTask {
            name: "water-pouring".into(),
            layouts: vec![0],
        }];
        schedule(&rows, "P01", &tasks).unwrap()
    }

    fn done() -> TrialStatus {
        TrialStatus::Done {
            file: "done.jsonl".into(),
        }
    }

    /// The files with the first `settled` trials done and trial `settled + 1` next.
    fn read(settled: usize, interrupted: Option<&str>) -> Input {
        let t = trials();
        let status = (0..t.len())
            .map(|i| match i.cmp(&settled) {
                std::cmp::Ordering::Less => done(),
                std::cmp::Ordering::Equal if interrupted.is_some() => TrialStatus::Interrupted {
                    file: interrupted.unwrap().into(),
                },
                _ => TrialStatus::Pending,
            })
            .collect();
        let next = match t.get(settled) {
            Some(trial) => Next::Trial {
                index: settled,
                trial: trial.clone(),
                interrupted: interrupted.map(PathBuf::from),
            },
            None => Next::Complete,
        };
        Input::Read { status, next }
    }

    fn decided(decision: Decision) -> Input {
        Input::Decided {
            decision,
            blind: true,
        }
    }

    fn screen(steps: &[Step]) -> (usize, bool, Option<usize>) {
        match steps {
            [
                Step::ShowScreen {
                    status,
                    blind,
                    home,
                    ..
                },
            ] => (
                status.iter().filter(|s| s.is_settled()).count(),
                *blind,
                home.as_ref().map(|t| t.number),
            ),
            other => panic!("not the study screen: {other:?}"),
        }
    }

    fn checklist(ok: bool) -> Checklist {
        use crate::study::preflight::{ArmReading, arm};
        let reading = if ok {
            ArmReading::Simulated
        } else {
            ArmReading::At {
                cm: 30.0,
                deg: 10.0,
                arrived: false,
            }
        };
        Checklist::new(vec![arm(&reading)])
    }

    fn logged(steps: &[Step]) -> Vec<(usize, bool, bool)> {
        steps
            .iter()
            .filter_map(|s| match s {
                Step::LogPreflight {
                    trial,
                    checklist,
                    overridden,
                } => Some((*trial, checklist.passed(), *overridden)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn the_first_trial_waits_for_the_pre_flight_and_a_failed_check_refuses_start() {
        let (w, _) = Workflow::new(true, true);
        let mut w = w.with_preflight();
        // The files say trial 2 is next: the checks run before the screen.
        assert_eq!(
            w.handle(read(1, None)),
            [Step::PreFlight {
                trial: trials()[1].clone()
            }]
        );
        assert!(
            w.handle(decided(Decision::Start)).is_empty(),
            "no screen yet"
        );
        let steps = w.handle(Input::Checked(checklist(false)));
        assert_eq!(logged(&steps), [(2, false, false)]);
        assert!(matches!(
            &steps[1],
            Step::ShowScreen { checklist: Some(c), .. } if !c.passed()
        ));
        // Start on a failed check checks again; still failing, the screen again, no trial.
        assert_eq!(w.handle(decided(Decision::Start)), [Step::ReadFiles]);
        assert!(matches!(
            &w.handle(read(1, None))[..],
            [Step::PreFlight { .. }]
        ));
        let steps = w.handle(Input::Checked(checklist(false)));
        assert!(!steps.iter().any(|s| matches!(s, Step::RunTrial { .. })));
        // Fixed (the arm brought home): Start checks again and starts at once.
        assert_eq!(w.handle(decided(Decision::Start)), [Step::ReadFiles]);
        w.handle(read(1, None));
        let steps = w.handle(Input::Checked(checklist(true)));
        assert_eq!(logged(&steps), [(2, true, false)]);
        assert!(matches!(&steps[1], Step::RunTrial { trial, .. } if trial.number == 2));
        // The run's later trials are not checked again.
        w.handle(Input::TrialEnded { quit: false });
        let steps = w.handle(read(2, None));
        assert!(matches!(
            &steps[..],
            [Step::ShowScreen {
                checklist: None,
                ..
            }]
        ));
    }

    #[test]
    fn an_override_starts_despite_a_failed_check_and_is_logged_and_a_resume_checks_again() {
        let (w, _) = Workflow::new(true, false);
        let mut w = w.with_preflight();
        w.handle(read(0, None));
        w.handle(Input::Checked(checklist(false)));
        let steps = w.handle(decided(Decision::Override));
        assert_eq!(logged(&steps), [(1, false, true)]);
        assert!(matches!(&steps[1], Step::RunTrial { trial, .. } if trial.number == 1));
        w.handle(Input::TrialEnded { quit: true });
        assert_eq!(w.handle(Input::Resume), [Step::ReadFiles]);
        assert!(matches!(
            &w.handle(read(0, None))[..],
            [Step::PreFlight { .. }]
        ));
        // Passing checks: the screen shows them, and Start starts with no second check.
        let steps = w.handle(Input::Checked(checklist(true)));
        assert!(matches!(&steps[1], Step::ShowScreen { checklist: Some(c), .. } if c.passed()));
        assert!(matches!(
            &w.handle(decided(Decision::Start))[..],
            [Step::RunTrial { .. }]
        ));
    }

    #[test]
    fn a_questionnaire_or_a_complete_study_needs_no_pre_flight() {
        let (w, _) = Workflow::new(true, false);
        let mut w = w.with_preflight();
        assert!(matches!(
            &w.handle(read(3, None))[..],
            [Step::ShowScreen {
                checklist: None,
                ..
            }]
        ));
    }

    #[test]
    fn start_runs_the_next_trial_and_its_end_reads_the_files_again() {
        let (mut w, steps) = Workflow::new(true, false);
        assert_eq!(steps, [Step::ReadFiles]);
        assert_eq!(screen(&w.handle(read(0, None))), (0, true, None));
        let steps = w.handle(decided(Decision::Start));
        assert_eq!(
            steps,
            [Step::RunTrial {
                trial: trials()[0].clone(),
                blind: true
            }]
        );
        assert!(matches!(w.state(), State::Running { trial } if trial.number == 1));
        // The screen's keys wait for the screen.
        assert!(w.handle(decided(Decision::Pause)).is_empty());
        assert_eq!(
            w.handle(Input::TrialEnded { quit: false }),
            [Step::ReadFiles]
        );
        assert_eq!(screen(&w.handle(read(1, None))), (1, true, None));
        // The complete study offers nothing to start.
        w.handle(decided(Decision::Start));
        w.handle(Input::TrialEnded { quit: false });
        assert_eq!(screen(&w.handle(read(3, None))), (3, true, None));
        assert_eq!(w.handle(decided(Decision::Start)), [Step::ReadFiles]);
    }

    #[test]
    fn a_real_arm_is_brought_home_to_the_next_trial_and_only_when_there_is_one() {
        let (mut w, _) = Workflow::new(true, true);
        assert_eq!(screen(&w.handle(read(1, None))), (1, true, Some(2)));
        w.handle(decided(Decision::Start));
        w.handle(Input::TrialEnded { quit: false });
        assert_eq!(screen(&w.handle(read(3, None))), (3, true, None));
    }

    #[test]
    fn an_interrupted_trial_is_marked_repeated_before_it_runs_again() {
        let (mut w, _) = Workflow::new(false, false);
        w.handle(read(1, Some("old.jsonl")));
        assert_eq!(
            w.handle(decided(Decision::Start)),
            [
                Step::MarkInterrupted {
                    file: "old.jsonl".into()
                },
                Step::RunTrial {
                    trial: trials()[1].clone(),
                    blind: true
                }
            ]
        );
    }

    #[test]
    fn repeat_marks_the_last_trial_and_reads_the_files_again() {
        let (mut w, _) = Workflow::new(true, false);
        w.handle(read(2, None));
        assert_eq!(
            w.handle(decided(Decision::RepeatLast)),
            [Step::MarkLastRepeated, Step::ReadFiles]
        );
        assert_eq!(w.state(), &State::Reading);
    }

    #[test]
    fn skip_writes_the_skipped_trial_with_its_reason_and_a_complete_study_skips_nothing() {
        let (mut w, _) = Workflow::new(true, false);
        w.handle(read(0, None));
        assert_eq!(
            w.handle(decided(Decision::Skip("arm fault".into()))),
            [
                Step::Skip {
                    trial: trials()[0].clone(),
                    reason: "arm fault".into()
                },
                Step::ReadFiles
            ]
        );
        w.handle(read(3, None));
        assert_eq!(
            w.handle(decided(Decision::Skip("late".into()))),
            [Step::ReadFiles]
        );
    }

    fn offered(steps: &[Step]) -> Option<Undo> {
        match steps {
            [Step::ShowScreen { undo, .. }] => undo.clone(),
            other => panic!("not the study screen: {other:?}"),
        }
    }

    #[test]
    fn the_last_repeat_or_skip_is_undone_until_a_trial_starts() {
        let (mut w, _) = Workflow::new(true, false);
        assert_eq!(offered(&w.handle(read(2, None))), None);
        w.handle(decided(Decision::RepeatLast));
        // The repeated trial (2) is the next one now.
        let repeat = Undo::Repeat {
            trial: trials()[1].clone(),
        };
        assert_eq!(offered(&w.handle(read(1, None))), Some(repeat.clone()));
        assert_eq!(
            w.handle(decided(Decision::Undo)),
            [Step::Undo(repeat), Step::ReadFiles]
        );
        assert_eq!(offered(&w.handle(read(2, None))), None, "undone once");
        assert_eq!(w.handle(decided(Decision::Undo)), [Step::ReadFiles]);
        // A skip, kept over a pause and resume, then a trial starts: nothing to undo.
        w.handle(read(2, None));
        w.handle(decided(Decision::Skip("tired".into())));
        let skip = Undo::Skip {
            trial: trials()[2].clone(),
        };
        assert_eq!(offered(&w.handle(read(3, None))), Some(skip.clone()));
        w.handle(decided(Decision::Pause));
        w.handle(Input::Resume);
        assert_eq!(offered(&w.handle(read(3, None))), Some(skip));
        w.handle(decided(Decision::RepeatLast));
        w.handle(read(2, None));
        w.handle(decided(Decision::Start));
        w.handle(Input::TrialEnded { quit: false });
        assert_eq!(offered(&w.handle(read(3, None))), None);
    }

    #[test]
    fn pause_stops_with_the_progress_and_resume_reads_the_files_again() {
        let (mut w, _) = Workflow::new(true, false);
        w.handle(read(2, None));
        assert_eq!(
            w.handle(decided(Decision::Pause)),
            [Step::Quit(Stop::Paused {
                settled: 2,
                total: 3
            })]
        );
        assert_eq!(w.state(), &State::Paused);
        assert!(w.handle(read(2, None)).is_empty(), "paused: nothing runs");
        assert!(w.handle(decided(Decision::Start)).is_empty());
        assert_eq!(w.handle(Input::Resume), [Step::ReadFiles]);
        assert_eq!(screen(&w.handle(read(2, None))), (2, true, None));
        // Resuming with the same command is the same as a new workflow.
        let (mut fresh, _) = Workflow::new(true, false);
        fresh.handle(read(2, None));
        assert_eq!(fresh, w);
    }

    #[test]
    fn quitting_a_trial_stops_the_study_at_that_trial() {
        let (mut w, _) = Workflow::new(true, false);
        w.handle(read(1, None));
        w.handle(decided(Decision::Start));
        assert_eq!(
            w.handle(Input::TrialEnded { quit: true }),
            [Step::Quit(Stop::QuitTrial { number: 2 })]
        );
        assert_eq!(w.state(), &State::Paused);
    }

    #[test]
    fn a_due_questionnaire_is_asked_before_the_screen_and_breaking_it_off_stops() {
        let labels = vec![Label {
            label: "A".into(),
            method: "lams".into(),
        }];
        let questionnaire = || Input::Read {
            status: vec![done(), done(), done()],
            next: Next::Questionnaire {
                task: "water-pouring".into(),
                labels: labels.clone(),
            },
        };
        let (mut w, _) = Workflow::new(true, true);
        assert_eq!(
            w.handle(questionnaire()),
            [Step::AskQuestionnaire {
                task: "water-pouring".into(),
                labels: labels.clone()
            }]
        );
        assert!(w.handle(decided(Decision::Start)).is_empty());
        assert_eq!(
            w.handle(Input::QuestionnaireEnded { complete: true }),
            [Step::ReadFiles]
        );
        w.handle(questionnaire());
        assert_eq!(
            w.handle(Input::QuestionnaireEnded { complete: false }),
            [Step::Quit(Stop::QuestionnaireBrokenOff)]
        );
    }

    #[test]
    fn the_screen_s_blind_is_kept_for_the_trial_and_the_screens_after_it() {
        let (mut w, _) = Workflow::new(true, false);
        w.handle(read(0, None));
        let steps = w.handle(Input::Decided {
            decision: Decision::Start,
            blind: false,
        });
        assert!(matches!(&steps[..], [Step::RunTrial { blind: false, .. }]));
        w.handle(Input::TrialEnded { quit: false });
        assert_eq!(screen(&w.handle(read(1, None))), (1, false, None));
        assert!(!w.blind());
        // A pause keeps what the screen showed too (for nothing: the process ends).
        w.handle(Input::Decided {
            decision: Decision::RepeatLast,
            blind: true,
        });
        assert!(w.blind());
    }
}
