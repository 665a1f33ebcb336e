//! `lams study run` on the terminal: [`run`] drives the study's workflow (`study::workflow`,
//! which says what comes next), performing its steps — the files read and marked through
//! `study::runner`, the pre-flight check before a run's first trial (measured by
//! `runtime::preflight`, shown on the study screen), the experimenter's screen between trials
//! (next trial, progress, start / repeat / skip / pause), the hold-to-run key that brings a real arm back to the start pose,
//! the preference questionnaire, and the trials themselves, run by the caller (through
//! `runtime::run`). The experimenter's consoles see the study screen too and may choose on it
//! (start, repeat, skip, blind, the e-stop); while the participant answers the questionnaire
//! they are told so.

use super::attach::{Arrival, ConsoleCommand, Screen, Server, StudyStep};
use super::{Ending, TerminalGuard};
use crate::arm::{ArmBackend, ArmCommand};
use crate::core::homing::Homing;
use crate::core::questionnaire::{Label, QuestionnaireRecord};
use crate::core::task::Task;
use crate::core::{Direction, Pose, Time};
use crate::session::{Latch, Release, StopOrigin};
use crate::store::config::{Config, Keyboard};
use crate::study::preflight::{self, ArmReading, Check, Checklist, PreflightRecord};
use crate::study::runner::Study;
use crate::study::schedule::ScheduledTrial;
use crate::study::workflow::{self, Decision, Stop, Workflow};
use crate::tui::keyboard::KeyStick;
use crate::tui::questionnaire::{Input, QuestionnaireForm, Step};
use crate::tui::study_screen::{StudyChoice, StudyScreen};
use crate::tui::theme::Theme;
use color_eyre::eyre::{Result, WrapErr, eyre};
use crossterm::event::{Event as TermEvent, KeyCode, KeyEventKind, KeyModifiers};
use std::time::{Duration, Instant};

/// The arm to bring home, for a real arm; `None` on the simulated arm (each trial starts a new
/// one at the start pose).
pub struct HomeArm<'a> {
    pub arm: &'a mut dyn ArmBackend,
    pub target: Pose,
    pub gripper: f64,
    pub homing: Homing,
}

const PERIOD: Duration = Duration::from_millis(20);

/// A SIGTERM, SIGHUP (the terminal went away) or SIGINT came. Once a trial has run, its
/// runtime's handlers stay installed for the life of the process, so the study's own screens
/// must watch for these themselves: each checks this flag every control period and ends (the
/// answers given so far are on disk, the study resumes where the files say).
static SIGNALLED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn signalled() -> bool {
    SIGNALLED.load(std::sync::atomic::Ordering::SeqCst)
}

/// Whether a study screen must end now: a signal came, or its terminal is gone. A terminal
/// whose other end closed (an SSH drop, the terminal window closed) reads as endless end of
/// file, which the terminal library polls for ever without telling; it is no terminal any more,
/// though, which is what is checked (`was_terminal`: it was one when the screen came up).
fn must_end(was_terminal: bool) -> bool {
    use std::io::IsTerminal;
    if was_terminal && !std::io::stdout().is_terminal() {
        if !signalled() {
            tracing::info!("the terminal is gone: the study stops");
        }
        SIGNALLED.store(true, std::sync::atomic::Ordering::SeqCst);
    }
    signalled()
}

/// The terminal's events for a study screen, read on a thread of their own. A terminal whose
/// other end closed reads as endless end of file, and the terminal library then loops inside
/// its poll for ever (at full CPU, never returning): read here, the screen's own loop goes on
/// meanwhile, sees the signal or the gone terminal, and ends. Dropped, the thread is stopped
/// (and waited for, unless it is caught in such a loop: the process ends soon after then).
struct TermKeys {
    rx: std::sync::mpsc::Receiver<TermEvent>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TermKeys {
    fn start() -> Result<TermKeys> {
        use std::sync::atomic::Ordering;
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stopping = stop.clone();
        let thread = std::thread::Builder::new()
            .name("lams-study-keys".into())
            .spawn(move || {
                while !stopping.load(Ordering::SeqCst) {
                    let event = match crossterm::event::poll(PERIOD) {
                        Ok(false) => continue,
                        Ok(true) => crossterm::event::read(),
                        Err(e) => Err(e),
                    };
                    match event {
                        Ok(event) => {
                            if tx.send(event).is_err() {
                                break;
                            }
                        }
                        Err(e) => {
                            // The terminal is gone: the receiver hears it as the end.
                            tracing::info!("terminal input failed: {e}");
                            break;
                        }
                    }
                }
            })
            .wrap_err("cannot read the terminal")?;
        Ok(TermKeys {
            rx,
            stop,
            thread: Some(thread),
        })
    }

    /// The next event within `wait`, if one came. The terminal's input ended, the study must
    /// end (`must_end` says so from then on).
    fn next(&self, wait: Duration) -> Option<TermEvent> {
        match self.rx.recv_timeout(wait) {
            Ok(event) => Some(event),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                SIGNALLED.store(true, std::sync::atomic::Ordering::SeqCst);
                None
            }
        }
    }
}

impl Drop for TermKeys {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let t0 = Instant::now();
            while !thread.is_finished() && t0.elapsed() < 4 * PERIOD {
                std::thread::sleep(Duration::from_millis(2));
            }
            if thread.is_finished() {
                let _ = thread.join();
            }
        }
    }
}

/// The terminal could not be written to: it is gone, and the study ends.
fn terminal_gone() {
    if !signalled() {
        tracing::info!("the terminal cannot be written to: the study stops");
    }
    SIGNALLED.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// Lets go of a screen's terminal. A terminal that is gone is not dropped: dropping shows the
/// cursor again, and its failure to is printed with `eprintln!`, which panics with stderr gone.
fn let_go(terminal: ratatui::DefaultTerminal) {
    if on_a_terminal() {
        drop(terminal);
    } else {
        std::mem::forget(terminal);
    }
}

/// Whether this process has a terminal now (a study screen checks it is still there).
fn on_a_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stdout().is_terminal()
}

/// Starts watching for the signals that end the study (once per process), on a thread of its
/// own; returns once they are watched.
fn watch_signals() -> Result<()> {
    static WATCHING: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if WATCHING.get().is_some() {
        return Ok(());
    }
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("lams-study-signals".into())
        .spawn(move || {
            let watch = async {
                use tokio::signal::unix::{SignalKind, signal};
                let mut term = signal(SignalKind::terminate())?;
                let mut hup = signal(SignalKind::hangup())?;
                let mut int = signal(SignalKind::interrupt())?;
                let _ = ready_tx.send(Ok(()));
                loop {
                    let which = tokio::select! {
                        _ = term.recv() => "SIGTERM",
                        _ = hup.recv() => "SIGHUP: the terminal went away",
                        _ = int.recv() => "SIGINT",
                    };
                    tracing::info!("{which}: the study stops");
                    SIGNALLED.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            };
            let outcome: std::io::Result<()> =
                super::current_thread().and_then(|rt| rt.block_on(watch));
            if let Err(e) = outcome {
                let _ = ready_tx.send(Err(e));
            }
        })
        .wrap_err("cannot watch for signals")?;
    match ready_rx.recv() {
        Ok(Ok(())) => {
            let _ = WATCHING.set(());
            Ok(())
        }
        Ok(Err(e)) => Err(eyre!("cannot watch for signals: {e}")),
        Err(_) => Err(eyre!("cannot watch for signals")),
    }
}

/// A participant's study, as `lams study run` drives it.
pub struct StudyRun<'a> {
    /// The participant's study on disk.
    pub study: &'a Study,
    /// The study's tasks, loaded: their titles and start poses.
    pub tasks: &'a [Task],
    /// The settings, with the command line's arm over them.
    pub config: &'a Config,
    pub theme: &'a Theme,
    /// The screens start blind (the participant does not see the method).
    pub blind: bool,
    /// The input devices' mappings and what was chosen: the study screens hear them too.
    pub inputs: &'a crate::input::InputOptions,
    /// No terminal (`--headless`): the screens are the consoles' only.
    pub headless: Option<Headless>,
}

/// How the study's screens run without a terminal (`lams study run --headless`): the study
/// screen is the consoles' (they start, repeat, skip, stop), and the participant answers the
/// questionnaire with their input device's screen commands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Headless {
    /// Unattended: the next trial starts by itself this long after the study screen came up,
    /// unless a console chose first or a stop holds; when the pre-flight check failed, the study
    /// pauses instead (running the command again checks again), and when every trial is
    /// settled it ends.
    pub auto_start: Option<Duration>,
}

impl StudyRun<'_> {
    fn task(&self, name: &str) -> Result<&Task> {
        self.tasks
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| eyre!("task {name} is not loaded"))
    }
}

/// The pre-flight's checks before `trial`: the arm (connected and read once; the study screen
/// follows it live while it brings the arm home), the LLM (`llm_check`: `None` when the plan
/// asks no LLM), the log folder, the consoles' socket and the plan.
pub fn checks(
    s: &StudyRun<'_>,
    trial: &ScheduledTrial,
    server: Option<&Server>,
    llm_check: &mut dyn FnMut(&ScheduledTrial) -> Option<Check>,
) -> Checklist {
    let arm = if !s.config.arm.is_real() {
        ArmReading::Simulated
    } else {
        match s
            .task(&trial.task)
            .and_then(|task| Ok((super::connect_arm(s.config, task)?, task)))
        {
            Err(e) => ArmReading::Unreachable(format!("{e:#}")),
            Ok((mut arm, task)) => {
                let reading = super::preflight::arm_reading(
                    &mut arm,
                    &task.start,
                    task.start_gripper,
                    &Homing::default(),
                    Duration::ZERO,
                );
                let _ = arm.send(&ArmCommand::Stop);
                reading
            }
        }
    };
    let (status, _) = s.study.state();
    let settled = status.iter().filter(|t| t.is_settled()).count();
    let mut list = vec![preflight::arm(&arm)];
    list.extend(llm_check(trial));
    list.push(super::preflight::logs(&s.study.log_dir));
    list.push(super::preflight::consoles(server));
    list.push(preflight::plan(
        &s.study.participant,
        &s.study.schedule,
        settled,
        Some(trial),
    ));
    Checklist::new(list)
}

/// Runs the study until it pauses: the study's workflow, its steps performed here, the
/// pre-flight's LLM check by `llm_check`, each trial by `run_trial` (the trial, its task, blind
/// or not, and the consoles).
pub fn run(
    s: StudyRun<'_>,
    mut server: Option<&mut Server>,
    mut llm_check: impl FnMut(&ScheduledTrial) -> Option<Check>,
    mut run_trial: impl FnMut(&ScheduledTrial, &Task, bool, Option<&mut Server>) -> Result<Ending>,
) -> Result<()> {
    watch_signals()?;
    let (workflow, steps) = Workflow::new(s.blind, s.config.arm.is_real());
    let mut workflow = workflow.with_preflight();
    let mut todo = std::collections::VecDeque::from(steps);
    while let Some(step) = todo.pop_front() {
        if signalled() {
            say(format!(
                "lams: study stopped by a signal; `lams study run --participant {}` resumes",
                s.study.participant
            ));
            return Ok(());
        }
        let input = match step {
            workflow::Step::ReadFiles => {
                let (status, next) = s.study.state();
                workflow::Input::Read { status, next }
            }
            workflow::Step::PreFlight { trial } => {
                if let Some(server) = server.as_deref() {
                    server.publish(Screen::Waiting("Pre-flight check…".into()));
                }
                eprintln!("lams: pre-flight check before trial {}…", trial.number);
                let list = checks(&s, &trial, server.as_deref(), &mut llm_check);
                workflow::Input::Checked(list)
            }
            workflow::Step::LogPreflight {
                trial,
                checklist,
                overridden,
            } => {
                let record = PreflightRecord::new(
                    crate::store::session_log::now_rfc3339(),
                    &s.study.participant,
                    trial,
                    &checklist,
                    overridden,
                );
                tracing::info!(
                    "pre-flight before trial {trial}: {:?}, failed {:?}",
                    record.outcome,
                    record.failed
                );
                s.study.record_preflight(&record)?;
                continue;
            }
            workflow::Step::ShowScreen {
                status,
                blind,
                home,
                checklist,
                undo,
            } => {
                let mut screen = StudyScreen::new(s.study.schedule.clone(), status, blind);
                screen.checklist = checklist;
                screen.undo = undo;
                if !s.config.arm.is_real() {
                    screen.arm = "simulated: every trial starts at the start pose".into();
                }
                // A real arm is brought back to the next trial's start by hand (hold h); the
                // trial connects on its own, after the screen let the arm go.
                let mut arm = match &home {
                    Some(trial) => {
                        let task = s.task(&trial.task)?;
                        Some((super::connect_arm(s.config, task)?, task))
                    }
                    None => None,
                };
                let home = arm.as_mut().map(|(arm, task)| HomeArm {
                    arm,
                    target: task.start,
                    gripper: task.start_gripper,
                    homing: Homing::default(),
                });
                let decision = match s.headless {
                    Some(h) => choose_headless(&mut screen, s.inputs, server.as_deref_mut(), h),
                    None => choose(
                        &mut screen,
                        s.theme,
                        &s.config.keyboard,
                        s.inputs,
                        home,
                        server.as_deref_mut(),
                    )?,
                };
                workflow::Input::Decided {
                    decision,
                    blind: screen.blind,
                }
            }
            workflow::Step::AskQuestionnaire { task, labels } => {
                let title = s.task(&task).map_or(task.clone(), |t| t.title.clone());
                // A real arm is reached for the stop only when it is pressed.
                let real = s.task(&task).ok().filter(|_| s.config.arm.is_real());
                let connect = real.map(|t| move || super::connect_arm(s.config, t));
                let connect = connect.as_ref().map(|c| c as ConnectArm<'_>);
                if let Some(scripted) = &s.inputs.scripted {
                    scripted.sight.questionnaire();
                }
                let complete = if s.headless.is_some() {
                    questionnaire_headless(
                        s.study,
                        &task,
                        labels,
                        &title,
                        s.inputs,
                        server.as_deref_mut(),
                        connect,
                    )
                } else {
                    questionnaire(
                        s.study,
                        &task,
                        labels,
                        &title,
                        s.theme,
                        s.inputs,
                        server.as_deref_mut(),
                        connect,
                    )
                };
                if let Some(scripted) = &s.inputs.scripted {
                    scripted.sight.idle();
                }
                let complete = complete?;
                workflow::Input::QuestionnaireEnded { complete }
            }
            workflow::Step::MarkInterrupted { file } => {
                s.study.mark_interrupted(&file)?;
                continue;
            }
            workflow::Step::MarkLastRepeated => {
                s.study.repeat_last()?;
                continue;
            }
            workflow::Step::Skip { trial, reason } => {
                s.study.skip(&trial, &reason)?;
                continue;
            }
            workflow::Step::Undo(undo) => {
                s.study.undo(&undo)?;
                continue;
            }
            workflow::Step::RunTrial { trial, blind } => {
                let task = s.task(&trial.task)?;
                let ending = run_trial(&trial, task, blind, server.as_deref_mut())?;
                workflow::Input::TrialEnded {
                    quit: ending == Ending::Quit,
                }
            }
            workflow::Step::Quit(why) => {
                match why {
                    Stop::Paused { settled, total } => say(format!(
                        "lams: study paused at {settled} of {total} trials; `lams study run \
                         --participant {}` resumes",
                        s.study.participant
                    )),
                    Stop::QuitTrial { number } => say(format!(
                        "lams: study paused during trial {number}; it runs again when the study \
                         resumes"
                    )),
                    // Asked again when the study resumes.
                    Stop::QuestionnaireBrokenOff => {}
                }
                return Ok(());
            }
        };
        todo.extend(workflow.handle(input));
    }
    Ok(())
}

/// A line for the experimenter on stderr, which may be gone with the terminal (then nothing:
/// a study that ends because its terminal went away must still end cleanly).
fn say(line: String) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// The hold-to-run key for homing: held as the keyboard's stick keys are (from a press until
/// the repeats that should follow it stop, or a release: `tui::keyboard::KeyStick`, with the
/// config's `[keyboard]` timings), and the arm driven toward the start only while it is held.
#[derive(Debug)]
pub struct HomeKey {
    held: KeyStick,
    moving: bool,
    /// Where the arm was at the last step, for the pre-flight's arm check.
    pub reading: Option<ArmReading>,
    /// Held back: by a latched e-stop, and after it until the key is let go.
    stopped: bool,
    rearm: bool,
}

impl HomeKey {
    pub fn new(keyboard: &Keyboard) -> HomeKey {
        HomeKey {
            held: KeyStick::new(keyboard),
            moving: false,
            reading: None,
            stopped: false,
            rearm: false,
        }
    }

    /// A press, repeat or release of the key at `now`.
    pub fn key(&mut self, kind: KeyEventKind, now: Time) {
        self.held.key(Direction::Up, kind, now);
    }

    /// Lets go at once (leaving the screen).
    pub fn release(&mut self) {
        self.held.release_all();
    }

    /// Held back by a latched e-stop (`true`), or no longer: the arm does not move while it
    /// holds, and after it only once the key was let go and pressed again (a key held through
    /// the stop and its release does not start homing).
    pub fn hold_back(&mut self, stopped: bool) {
        if stopped {
            // The e-stop itself stops the arm.
            self.moving = false;
            self.rearm = true;
        }
        self.stopped = stopped;
    }

    /// One control period: polls the arm, sends the homing twist while the key is held and
    /// the arm is not there yet, else a zero twist and Stop once after moving. Returns the line
    /// the screen shows about the arm.
    pub fn step(&mut self, h: &mut HomeArm<'_>, now: Time) -> String {
        let state = match h.arm.poll(now) {
            Ok(state) => state,
            Err(e) => {
                self.moving = false;
                self.reading = Some(ArmReading::Unreachable(e.to_string()));
                return format!("no arm: {e}");
            }
        };
        let arrived = h
            .homing
            .arrived(&state.pose, state.gripper, &h.target, h.gripper);
        self.reading = Some(ArmReading::At {
            cm: state.pose.distance_cm(&h.target),
            deg: state.pose.angle_to_deg(&h.target),
            arrived,
        });
        let held = !self.held.stick(now).is_neutral();
        if self.rearm && !held && !self.stopped {
            self.rearm = false;
        }
        if held && !arrived && !self.stopped && !self.rearm {
            let twist = h
                .homing
                .twist(&state.pose, state.gripper, &h.target, h.gripper);
            let _ = h.arm.send(&ArmCommand::Move(twist));
            self.moving = true;
        } else if self.moving {
            let _ = h.arm.send(&ArmCommand::Move(crate::core::Twist::ZERO));
            let _ = h.arm.send(&ArmCommand::Stop);
            self.moving = false;
        }
        if arrived {
            "at the start pose".into()
        } else {
            format!(
                "{:.1} cm and {:.0}° from the start pose: hold h to bring it there",
                state.pose.distance_cm(&h.target),
                state.pose.angle_to_deg(&h.target)
            )
        }
    }
}

/// Stops a homing arm at once.
fn stop_home(home: &mut Option<HomeArm<'_>>) {
    if let Some(h) = home.as_mut() {
        let _ = h.arm.send(&ArmCommand::Stop);
    }
}

/// The emergency stop of the study's screens (between trials, while homing, the questionnaire,
/// the pre-flight check): the same latched stop as during a trial, with the same rule for its
/// release (`session::Latch`: only where the arm is seen; a console releases its own). Each
/// screen hands it its keys, the gamepad's buttons and the consoles' commands; a press goes to
/// the arm, when one is connected, as an emergency stop (a zero twist, Stop, then the arm's own
/// e-stop), a release clears it there. Every press and release is written to lams' log with the
/// screen and the place it came from.
#[derive(Debug)]
pub struct ScreenStop {
    latch: Latch,
    /// The screen, for the log ("study screen", "questionnaire").
    screen: &'static str,
}

impl ScreenStop {
    pub fn new(screen: &'static str) -> ScreenStop {
        ScreenStop {
            latch: Latch::default(),
            screen,
        }
    }

    pub fn latched(&self) -> bool {
        self.latch.latched()
    }

    /// The stop pressed at `from`: latched, and sent to `arm`.
    pub fn press(&mut self, from: StopOrigin, arm: Option<&mut dyn ArmBackend>) {
        self.latch.latch(from);
        tracing::warn!(screen = self.screen, from = %from, "e-stop pressed");
        if let Some(arm) = arm {
            let _ = arm.send(&ArmCommand::Move(crate::core::Twist::ZERO));
            let _ = arm.send(&ArmCommand::Stop);
            if let Err(e) = arm.send(&ArmCommand::EmergencyStop) {
                tracing::error!(screen = self.screen, "the arm did not take the e-stop: {e}");
            }
        }
    }

    /// A release asked at `from`: the stop lets go where the rule allows it, and the arm's
    /// stop is cleared then. Returns what the screen tells, if anything.
    pub fn release(
        &mut self,
        from: StopOrigin,
        arm: Option<&mut dyn ArmBackend>,
    ) -> Option<String> {
        match self.latch.release(from) {
            Release::NotLatched => None,
            Release::Released => {
                tracing::warn!(screen = self.screen, from = %from, "e-stop released");
                if let Some(arm) = arm {
                    let _ = arm.send(&ArmCommand::ClearFaults);
                }
                Some("Stop released".into())
            }
            Release::Held(held_by) => {
                tracing::warn!(
                    screen = self.screen,
                    from = %from,
                    held_by = ?held_by,
                    "e-stop release refused"
                );
                Some(Latch::held_message(from, &held_by))
            }
        }
    }

    /// A console's command, if it is a stop's (true then: it is taken).
    pub fn console(
        &mut self,
        console: u32,
        command: &ConsoleCommand,
        arm: Option<&mut dyn ArmBackend>,
    ) -> Option<Option<String>> {
        let from = StopOrigin::Console(console);
        match command {
            ConsoleCommand::EStop => {
                self.press(from, arm);
                Some(None)
            }
            ConsoleCommand::ReleaseStop => Some(self.release(from, arm)),
            _ => None,
        }
    }

    /// The gamepad's B, and its Start while the stop holds (the stop, its release), if `pad`
    /// is one of them (`Some` then, with what the screen tells).
    pub fn pad(
        &mut self,
        pad: StudyPad,
        arm: Option<&mut dyn ArmBackend>,
    ) -> Option<Option<String>> {
        match pad {
            StudyPad::EStop(from) => {
                self.press(from, arm);
                Some(None)
            }
            StudyPad::Start(from) if self.latched() => Some(self.release(from, arm)),
            _ => None,
        }
    }

    /// A key of the terminal at the robot PC, if it is a stop's: the stop (Space only outside
    /// text, F12, Ctrl-Space), or Enter while the stop holds.
    pub fn key(
        &mut self,
        key: &crossterm::event::KeyEvent,
        typing: bool,
        arm: Option<&mut dyn ArmBackend>,
    ) -> Option<Option<String>> {
        use crate::tui::keymap::{self, KeyCommand, KeyScope};
        if key.kind != KeyEventKind::Press {
            return None;
        }
        if is_stop_key(key, typing) {
            self.press(StopOrigin::Terminal, arm);
            return Some(None);
        }
        let release = keymap::command(KeyScope::Main, key) == Some(KeyCommand::ReleaseStop);
        (release && self.latched()).then(|| self.release(StopOrigin::Terminal, arm))
    }

    /// What the screens say while the stop holds: where it was pressed, and how it is released.
    pub fn line(&self) -> Option<String> {
        let held_by = self.latch.held_by();
        if held_by.is_empty() {
            return None;
        }
        let places: Vec<String> = held_by.iter().map(ToString::to_string).collect();
        let release = if held_by.iter().any(|o| o.at_robot()) {
            "Enter (or Start) at the robot PC releases it".to_string()
        } else {
            "Enter there, or at the robot PC, releases it".to_string()
        };
        Some(format!("pressed at {}: {release}", places.join(", ")))
    }
}

/// The input devices' buttons on the study's screens: the stop (the gamepad's B, a device's
/// e-stop), Start (release the stop, or confirm an answer: a device's confirm too), and the
/// D-pad's up, down and left (the questionnaire's; a device's choose and back too).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyPad {
    EStop(StopOrigin),
    Start(StopOrigin),
    Up,
    Down,
    Left,
}

/// The input devices on a study screen: their buttons, until the receiver goes.
fn study_pad(
    inputs: &crate::input::InputOptions,
) -> tokio::sync::mpsc::UnboundedReceiver<StudyPad> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let _ = spawn_pad(inputs, tx);
    rx
}

/// The arm being brought home, if there is one, for the stop.
fn home_arm<'a>(home: &'a mut Option<HomeArm<'_>>) -> Option<&'a mut dyn ArmBackend> {
    home.as_mut().map(|h| &mut *h.arm as &mut dyn ArmBackend)
}

/// The choice a console made on the study screen, if the screen allows it now: a trial to
/// start, a trial to repeat, a reason to skip with.
fn console_choice(screen: &StudyScreen, step: StudyStep) -> Option<Decision> {
    match step {
        StudyStep::Start => screen.next().map(|_| Decision::Start),
        StudyStep::Override => {
            (screen.checks_failed() && screen.next().is_some()).then_some(Decision::Override)
        }
        StudyStep::RepeatLast => screen.last_settled().map(|_| Decision::RepeatLast),
        StudyStep::Undo => screen.undo.as_ref().map(|_| Decision::Undo),
        StudyStep::Skip(reason) => {
            let reason = reason.trim();
            let fits = !reason.is_empty()
                && reason.chars().count() <= crate::tui::study_screen::MAX_REASON
                && !reason.chars().any(char::is_control);
            (fits && screen.next().is_some()).then(|| Decision::Skip(reason.to_string()))
        }
    }
}

/// What came for the study screen since the last look, taken as both study screens take it:
/// the input devices' stop and release, the consoles' stop, release, blind and choices (a
/// choice ends the screen: the arm being brought home, if any, is stopped first). `told` keeps
/// what the stop last said (a release refused).
fn take_study_commands(
    screen: &mut StudyScreen,
    stop: &mut ScreenStop,
    told: &mut Option<String>,
    pad: &mut tokio::sync::mpsc::UnboundedReceiver<StudyPad>,
    server: Option<&mut Server>,
    home: &mut Option<HomeArm<'_>>,
) -> Option<Decision> {
    while let Ok(button) = pad.try_recv() {
        if let Some(said) = stop.pad(button, home_arm(home)) {
            *told = said;
        }
    }
    let server = server?;
    while let Some(message) = server.try_recv() {
        let Arrival::Command(command) = message.arrival else {
            continue;
        };
        if let Some(said) = stop.console(message.console, &command, home_arm(home)) {
            *told = said;
            continue;
        }
        match command {
            ConsoleCommand::ToggleBlind => screen.blind = !screen.blind,
            ConsoleCommand::Study(step) if !stop.latched() => {
                if let Some(decision) = console_choice(screen, step) {
                    stop_home(home);
                    server.publish(Screen::Waiting("Starting…".into()));
                    return Some(decision);
                }
            }
            // A trial's commands wait for a trial.
            _ => {}
        }
    }
    None
}

/// The study screen's stop line (with what the stop last told, until it is released), and
/// the screen sent to the consoles when it changed.
fn show_study(
    screen: &mut StudyScreen,
    stop: &ScreenStop,
    told: &mut Option<String>,
    server: Option<&mut Server>,
    shown: &mut Option<StudyScreen>,
) {
    screen.stop = stop.line().map(|line| {
        told.as_ref()
            .map_or(line.clone(), |t| format!("{t}. {line}"))
    });
    if !stop.latched() {
        *told = None;
    }
    if let Some(server) = server
        && shown.as_ref() != Some(screen)
    {
        server.publish(Screen::Study(Box::new(screen.clone())));
        *shown = Some(screen.clone());
    }
}

/// Shows the study screen until the experimenter chooses, here or on a console of `server`;
/// holding `h` here drives `home` toward the start pose meanwhile (only while held, under the
/// arm's safety layer). The e-stop is the study screens' own ([`ScreenStop`]): while it holds
/// the arm does not move and nothing is chosen but pausing.
pub fn choose(
    screen: &mut StudyScreen,
    theme: &Theme,
    keyboard: &Keyboard,
    inputs: &crate::input::InputOptions,
    mut home: Option<HomeArm<'_>>,
    mut server: Option<&mut Server>,
) -> Result<Decision> {
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = TerminalGuard { enhanced: false };
    let terminal_was = on_a_terminal();
    let keys = TermKeys::start()?;
    let t0 = Instant::now();
    let mut key_h = HomeKey::new(keyboard);
    let mut stop = ScreenStop::new("study screen");
    let mut pad = study_pad(inputs);
    let mut shown: Option<StudyScreen> = None;
    // What the screen last told of the stop (a release refused), until the next act.
    let mut told: Option<String> = None;
    loop {
        if must_end(terminal_was) {
            stop_home(&mut home);
            let_go(terminal);
            return Ok(Decision::Pause);
        }
        if let Some(decision) = take_study_commands(
            screen,
            &mut stop,
            &mut told,
            &mut pad,
            server.as_deref_mut(),
            &mut home,
        ) {
            return Ok(decision);
        }
        key_h.hold_back(stop.latched());
        if let Some(h) = home.as_mut() {
            screen.arm = key_h.step(h, t0.elapsed());
            // The checklist follows the arm as it is brought home.
            if let (Some(list), Some(reading)) = (screen.checklist.as_mut(), &key_h.reading) {
                list.set(preflight::arm(reading));
            }
        }
        show_study(screen, &stop, &mut told, server.as_deref_mut(), &mut shown);
        if terminal.draw(|f| screen.render(theme, f)).is_err() {
            terminal_gone();
            continue;
        }
        let Some(TermEvent::Key(key)) = keys.next(PERIOD) else {
            continue;
        };
        let now = t0.elapsed();
        // The stop holds homing back itself (and keeps it back until h is let go).
        if let Some(said) = stop.key(&key, screen.typing(), home_arm(&mut home)) {
            told = said;
            continue;
        }
        if key.code == KeyCode::Char('h') && !screen.typing() {
            key_h.key(key.kind, now);
            continue;
        }
        if key.kind != KeyEventKind::Press {
            continue;
        }
        let decision = match screen.key(key) {
            StudyChoice::Nothing
            | StudyChoice::Home(_)
            | StudyChoice::EStop
            | StudyChoice::ReleaseStop => continue,
            StudyChoice::Start => Decision::Start,
            StudyChoice::RepeatLast => Decision::RepeatLast,
            StudyChoice::Skip(reason) => Decision::Skip(reason),
            StudyChoice::Undo => Decision::Undo,
            StudyChoice::Pause => Decision::Pause,
            StudyChoice::Override => Decision::Override,
        };
        stop_home(&mut home);
        return Ok(decision);
    }
}

/// How the questionnaire reaches a real arm for its stop: it is not connected while the
/// participant answers, and is connected when the stop is pressed.
pub type ConnectArm<'a> = &'a dyn Fn() -> Result<crate::arm::safety::Safe<Box<dyn ArmBackend>>>;

/// The arm for a stop pressed on a screen that has none connected: connected now through
/// `connect`, if there is one (a real arm), and kept for the release.
fn arm_on_demand<'a>(
    arm: &'a mut Option<crate::arm::safety::Safe<Box<dyn ArmBackend>>>,
    connect: Option<ConnectArm<'_>>,
) -> Option<&'a mut dyn ArmBackend> {
    if arm.is_none()
        && let Some(connect) = connect
    {
        match connect() {
            Ok(connected) => *arm = Some(connected),
            Err(e) => tracing::error!("the stop could not reach the arm: {e:#}"),
        }
    }
    arm.as_mut().map(|a| a as &mut dyn ArmBackend)
}

/// Asks the questionnaire of `task`, writing each answer as it is given, in a new file. Returns
/// false when the experimenter broke off (Ctrl-C): the answers so far are kept, and it is
/// resumed next time at its first unanswered question, the earlier answers shown and
/// changeable (as after a crash). The e-stop works here as on every screen (the arm is reached through `connect`); while
/// it holds, Enter and Start release it and confirm nothing.
#[allow(clippy::too_many_arguments)]
pub fn questionnaire(
    study: &Study,
    task: &str,
    labels: Vec<Label>,
    task_title: &str,
    theme: &Theme,
    inputs: &crate::input::InputOptions,
    mut server: Option<&mut Server>,
    connect: Option<ConnectArm<'_>>,
) -> Result<bool> {
    let earlier = study.answered(task);
    let mut log = study.questionnaire(task)?;
    let mut form = QuestionnaireForm::resume(task_title, labels, earlier.as_ref());
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = TerminalGuard { enhanced: false };
    let terminal_was = on_a_terminal();
    let keys = TermKeys::start()?;
    // The participant may answer with the gamepad: D-pad up/down to choose, left to go back,
    // Start to confirm.
    let mut pad = study_pad(inputs);
    let mut stop = ScreenStop::new("questionnaire");
    let mut arm = None;
    let waiting = format!("The participant is answering the questionnaire on {task_title}");
    let mut shown = None;
    loop {
        // A signal ends it as Ctrl-C does: the answers given are on disk.
        if must_end(terminal_was) {
            let_go(terminal);
            return Ok(false);
        }
        answering_consoles(
            server.as_deref_mut(),
            &mut stop,
            &mut arm,
            connect,
            &waiting,
            &mut shown,
        );
        let drawn = terminal.draw(|f| {
            f.render_widget(ratatui::widgets::Block::new().style(theme.base()), f.area());
            let mut area = f.area();
            if let Some(line) = stop.line() {
                let top = ratatui::layout::Rect { height: 1, ..area };
                f.render_widget(
                    ratatui::widgets::Paragraph::new(format!("■ E-STOP — {line}"))
                        .style(theme.error()),
                    top,
                );
                area.y += 1;
                area.height = area.height.saturating_sub(1);
            }
            form.render(theme, f, area)
        });
        if drawn.is_err() {
            terminal_gone();
            continue;
        }
        let input = if let Ok(button) = pad.try_recv() {
            let Some(input) = pad_answer(button, &mut stop, &mut arm, connect) else {
                continue;
            };
            input
        } else {
            let Some(TermEvent::Key(key)) = keys.next(PERIOD) else {
                continue;
            };
            if key.kind != KeyEventKind::Press {
                continue;
            }
            let typing = form.current().is_none();
            if is_stop_key(&key, typing) {
                stop.press(StopOrigin::Terminal, arm_on_demand(&mut arm, connect));
                continue;
            }
            if stop.latched() && key.code == KeyCode::Enter {
                stop.release(
                    StopOrigin::Terminal,
                    arm.as_mut().map(|a| a as &mut dyn ArmBackend),
                );
                continue;
            }
            if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
                return Ok(false);
            }
            match key.code {
                KeyCode::Up => Input::Up,
                KeyCode::Down => Input::Down,
                KeyCode::Enter => Input::Confirm,
                KeyCode::Left if !typing => Input::Back,
                KeyCode::Backspace if typing => Input::Delete,
                KeyCode::Backspace | KeyCode::Esc => Input::Back,
                KeyCode::Char(c) if typing => Input::Char(c),
                _ => continue,
            }
        };
        if write_answer(form.input(input), &mut log)? {
            return Ok(true);
        }
    }
}

/// The questionnaire's consoles: their stops are taken (their other commands wait for a trial),
/// and they are told the participant is answering (`waiting`), with the stop when it holds.
fn answering_consoles(
    server: Option<&mut Server>,
    stop: &mut ScreenStop,
    arm: &mut Option<crate::arm::safety::Safe<Box<dyn ArmBackend>>>,
    connect: Option<ConnectArm<'_>>,
    waiting: &str,
    shown: &mut Option<String>,
) {
    let Some(server) = server else {
        return;
    };
    while let Some(message) = server.try_recv() {
        if let Arrival::Command(command) = message.arrival {
            let from = StopOrigin::Console(message.console);
            match command {
                ConsoleCommand::EStop => stop.press(from, arm_on_demand(arm, connect)),
                ConsoleCommand::ReleaseStop => {
                    stop.release(from, arm.as_mut().map(|a| a as &mut dyn ArmBackend));
                }
                _ => {}
            }
        }
    }
    let now = match stop.line() {
        Some(line) => format!("{waiting}\n■ E-STOP — {line}"),
        None => waiting.to_string(),
    };
    if shown.as_ref() != Some(&now) {
        server.publish(Screen::Waiting(now.clone()));
        *shown = Some(now);
    }
}

/// An input device's button on the questionnaire: the stop and its release are taken here
/// (`None`), the rest is the form's input.
fn pad_answer(
    button: StudyPad,
    stop: &mut ScreenStop,
    arm: &mut Option<crate::arm::safety::Safe<Box<dyn ArmBackend>>>,
    connect: Option<ConnectArm<'_>>,
) -> Option<Input> {
    let latched = stop.latched();
    Some(match button {
        StudyPad::EStop(from) => {
            stop.press(from, arm_on_demand(arm, connect));
            return None;
        }
        StudyPad::Start(from) if latched => {
            stop.release(from, arm.as_mut().map(|a| a as &mut dyn ArmBackend));
            return None;
        }
        StudyPad::Start(_) => Input::Confirm,
        StudyPad::Up => Input::Up,
        StudyPad::Down => Input::Down,
        StudyPad::Left => Input::Back,
    })
}

/// Writes what the form's `step` answered, as it is given; true when the questionnaire is done.
fn write_answer(
    step: Step,
    log: &mut crate::store::questionnaire::QuestionnaireLog,
) -> Result<bool> {
    match step {
        Step::Nothing => {}
        Step::Answered {
            question,
            label,
            method,
        } => log.write(&QuestionnaireRecord::Answer {
            question,
            label,
            method,
        })?,
        Step::Done { comment } => {
            if let Some(text) = comment {
                log.write(&QuestionnaireRecord::Comment { text })?;
            }
            log.write(&QuestionnaireRecord::QuestionnaireEnd)?;
            return Ok(true);
        }
    }
    Ok(false)
}

/// [`questionnaire`] without a terminal: the participant answers with their input device's
/// screen commands (choose, back, confirm), each answer written as it is given; the consoles are
/// told and may stop. Returns false when a signal broke it off (resumed as after a crash).
pub fn questionnaire_headless(
    study: &Study,
    task: &str,
    labels: Vec<Label>,
    task_title: &str,
    inputs: &crate::input::InputOptions,
    mut server: Option<&mut Server>,
    connect: Option<ConnectArm<'_>>,
) -> Result<bool> {
    let earlier = study.answered(task);
    let mut log = study.questionnaire(task)?;
    let mut form = QuestionnaireForm::resume(task_title, labels, earlier.as_ref());
    let mut pad = study_pad(inputs);
    let mut stop = ScreenStop::new("questionnaire");
    let mut arm = None;
    let waiting = format!("The participant is answering the questionnaire on {task_title}");
    let mut shown = None;
    loop {
        if signalled() {
            return Ok(false);
        }
        answering_consoles(
            server.as_deref_mut(),
            &mut stop,
            &mut arm,
            connect,
            &waiting,
            &mut shown,
        );
        let Ok(button) = pad.try_recv() else {
            std::thread::sleep(PERIOD);
            continue;
        };
        let Some(input) = pad_answer(button, &mut stop, &mut arm, connect) else {
            continue;
        };
        if write_answer(form.input(input), &mut log)? {
            return Ok(true);
        }
    }
}

/// [`choose`] without a terminal: the study screen is the consoles' (start, repeat, skip, undo,
/// blind, the stop), the input devices' stop and release work as on the terminal's screen, and
/// with `auto_start` the next trial starts by itself after that pause (see [`Headless`]).
pub fn choose_headless(
    screen: &mut StudyScreen,
    inputs: &crate::input::InputOptions,
    mut server: Option<&mut Server>,
    headless: Headless,
) -> Decision {
    let t0 = Instant::now();
    let mut stop = ScreenStop::new("study screen");
    let mut pad = study_pad(inputs);
    let mut shown: Option<StudyScreen> = None;
    let mut told: Option<String> = None;
    loop {
        if signalled() {
            return Decision::Pause;
        }
        if let Some(decision) = take_study_commands(
            screen,
            &mut stop,
            &mut told,
            &mut pad,
            server.as_deref_mut(),
            &mut None,
        ) {
            return decision;
        }
        show_study(screen, &stop, &mut told, server.as_deref_mut(), &mut shown);
        if let Some(wait) = headless.auto_start
            && t0.elapsed() >= wait
            && !stop.latched()
        {
            if screen.next().is_none() {
                say("lams: every trial of the study is settled".into());
                return Decision::Pause;
            }
            if screen.checks_failed() {
                say(
                    "lams: the pre-flight check failed: the study pauses (run the same command \
                     to check again, or override it on a console)"
                        .into(),
                );
                return Decision::Pause;
            }
            if let Some(server) = server.as_deref_mut() {
                server.publish(Screen::Waiting("Starting…".into()));
            }
            return Decision::Start;
        }
        std::thread::sleep(PERIOD);
    }
}

/// Whether `key` is the e-stop on a study screen: F12 and Ctrl-Space always, Space where it is
/// not text.
fn is_stop_key(key: &crossterm::event::KeyEvent, typing: bool) -> bool {
    use crate::tui::keymap::{self, KeyCommand, KeyScope};
    keymap::is_text_free_stop(key)
        || (!typing && keymap::command(KeyScope::Main, key) == Some(KeyCommand::EStop))
}

/// Forwards the input devices' stops, Start, D-pad and screen commands as the study screens'
/// buttons until the receiver goes.
fn spawn_pad(
    inputs: &crate::input::InputOptions,
    tx: tokio::sync::mpsc::UnboundedSender<StudyPad>,
) -> Option<std::thread::JoinHandle<()>> {
    use crate::core::Direction;
    use crate::input::{Command, InputEvent, Ui, origin};
    let mut input_rx = crate::input::spawn(inputs);
    std::thread::Builder::new()
        .name("lams-study-pad".into())
        .spawn(move || {
            while let Some(ev) = input_rx.blocking_recv() {
                // The screen is gone: let the sources go (a device held for lams is released
                // for the next screen), also while only sticks come.
                if tx.is_closed() {
                    break;
                }
                let input = match ev {
                    InputEvent::Command(_, Command::DPad(Direction::Up))
                    | InputEvent::Ui(_, Ui::Up) => StudyPad::Up,
                    InputEvent::Command(_, Command::DPad(Direction::Down))
                    | InputEvent::Ui(_, Ui::Down) => StudyPad::Down,
                    InputEvent::Command(_, Command::DPad(Direction::Left))
                    | InputEvent::Ui(_, Ui::Left | Ui::Back) => StudyPad::Left,
                    InputEvent::Command(s, Command::ReleaseStop)
                    | InputEvent::Ui(s, Ui::Confirm) => StudyPad::Start(origin(s)),
                    InputEvent::Command(s, Command::EStop) => StudyPad::EStop(origin(s)),
                    _ => continue,
                };
                if tx.send(input).is_err() {
                    break;
                }
            }
        })
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::safety::{Safe, SafetyConfig};
    use crate::arm::sim::{SimArm, SimConfig};

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
    }

    /// The study screens' stop: sent to the arm as its e-stop, released only where the arm is
    /// seen (a console's Enter does not release one pressed at the robot PC; its own, it does).
    #[test]
    fn the_study_screens_stop_is_the_arms_e_stop_and_released_where_the_arm_is_seen() {
        let at = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let mut arm = Safe::new(
            SimArm::new(SimConfig::default(), at, 0.0),
            SafetyConfig::default(),
        )
        .unwrap();
        let mut stop = ScreenStop::new("study screen");
        let faults = |arm: &mut Safe<SimArm>| arm.poll(ms(0)).unwrap().faults;
        stop.press(StopOrigin::Terminal, Some(&mut arm));
        assert!(stop.latched());
        assert!(!faults(&mut arm).is_empty(), "the arm's own e-stop");
        let told = stop.release(StopOrigin::Console(1), Some(&mut arm));
        assert!(
            stop.latched(),
            "a console cannot release the robot PC's stop"
        );
        assert!(told.unwrap().contains("release it there"));
        assert!(!faults(&mut arm).is_empty());
        assert_eq!(
            stop.release(StopOrigin::Gamepad, Some(&mut arm)).as_deref(),
            Some("Stop released")
        );
        assert!(!stop.latched());
        assert!(faults(&mut arm).is_empty(), "cleared at the arm");
        // A console's own stop it releases itself.
        stop.press(StopOrigin::Console(2), None);
        assert!(stop.line().unwrap().contains("console 2"));
        stop.release(StopOrigin::Console(2), None);
        assert!(!stop.latched());
        // The keys: Space outside text, F12 and Ctrl-Space always, Enter only while latched.
        use crossterm::event::{KeyEvent, KeyModifiers};
        let key = |c| KeyEvent::new(c, KeyModifiers::NONE);
        assert!(
            stop.key(&key(KeyCode::Enter), false, None).is_none(),
            "Enter starts"
        );
        assert!(
            stop.key(&key(KeyCode::Char(' ')), true, None).is_none(),
            "Space types"
        );
        assert!(stop.key(&key(KeyCode::F(12)), true, None).is_some());
        assert!(stop.latched());
        assert!(stop.key(&key(KeyCode::Enter), true, None).is_some());
        assert!(!stop.latched());
        let ctrl_space = KeyEvent::new(KeyCode::Char(' '), KeyModifiers::CONTROL);
        assert!(stop.key(&ctrl_space, true, None).is_some());
        assert!(
            stop.pad(StudyPad::Start(StopOrigin::Gamepad), None)
                .is_some()
        );
        assert!(!stop.latched());
        assert!(
            stop.pad(StudyPad::Start(StopOrigin::Gamepad), None)
                .is_none(),
            "Start confirms then"
        );
        assert!(
            stop.pad(StudyPad::EStop(StopOrigin::Gamepad), None)
                .is_some()
        );
        assert!(stop.line().unwrap().contains("the gamepad"));
    }

    #[test]
    fn the_arm_moves_home_only_while_h_is_held_and_stops_when_let_go() {
        let target = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let away = Pose::from_kinova([40.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let mut arm = Safe::new(
            SimArm::new(SimConfig::default(), away, 0.0),
            SafetyConfig::default(),
        )
        .unwrap();
        let mut home = HomeArm {
            arm: &mut arm,
            target,
            gripper: 0.0,
            homing: Homing::default(),
        };
        let mut k = HomeKey::new(&Keyboard::default());
        let at = |home: &mut HomeArm<'_>, t: u64| home.arm.poll(ms(t)).unwrap().pose;
        // Not held: nothing moves.
        for t in (0..400).step_by(20) {
            k.step(&mut home, ms(t));
        }
        assert!(at(&mut home, 400).distance_cm(&away) < 1e-9);
        // Held with key repeats for 2 s: it moves toward the start.
        k.key(KeyEventKind::Press, ms(400));
        for t in (400..2400).step_by(20) {
            if t % 60 == 0 && t > 900 {
                k.key(KeyEventKind::Repeat, ms(t));
            }
            k.step(&mut home, ms(t));
        }
        let moved = at(&mut home, 2400);
        assert!(
            moved.distance_cm(&target) < away.distance_cm(&target) - 3.0,
            "{moved:?}"
        );
        // The repeats stop: the hold ends after the repeat hold and the arm stays where it is.
        for t in (2400..3000).step_by(20) {
            k.step(&mut home, ms(t));
        }
        let still = at(&mut home, 3000);
        for t in (3000..4000).step_by(20) {
            k.step(&mut home, ms(t));
        }
        assert!(
            at(&mut home, 4000).distance_cm(&still) < 1e-6,
            "no motion after the key"
        );
        // Held long enough, it arrives and stops by itself.
        k.key(KeyEventKind::Press, ms(4000));
        let mut line = String::new();
        for t in (4000..30000).step_by(20) {
            k.key(KeyEventKind::Repeat, ms(t));
            line = k.step(&mut home, ms(t));
        }
        assert_eq!(line, "at the start pose");
        let end = at(&mut home, 30000);
        assert!(end.distance_cm(&target) <= 0.5);
    }
}
