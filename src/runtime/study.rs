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
    let (workflow, steps) = Workflow::new(s.blind, s.config.arm.is_real());
    let mut workflow = workflow.with_preflight();
    let mut todo = std::collections::VecDeque::from(steps);
    while let Some(step) = todo.pop_front() {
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
                let decision = choose(
                    &mut screen,
                    s.theme,
                    &s.config.keyboard,
                    home,
                    server.as_deref_mut(),
                )?;
                workflow::Input::Decided {
                    decision,
                    blind: screen.blind,
                }
            }
            workflow::Step::AskQuestionnaire { task, labels } => {
                let title = s.task(&task).map_or(task.clone(), |t| t.title.clone());
                let complete = questionnaire(
                    s.study,
                    &task,
                    labels,
                    &title,
                    s.theme,
                    server.as_deref_mut(),
                )?;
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
                    Stop::Paused { settled, total } => eprintln!(
                        "lams: study paused at {settled} of {total} trials; `lams study run \
                         --participant {}` resumes",
                        s.study.participant
                    ),
                    Stop::QuitTrial { number } => eprintln!(
                        "lams: study paused during trial {number}; it runs again when the study \
                         resumes"
                    ),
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

/// The hold-to-run key for homing: held as the keyboard's stick keys are (from a press until
/// the repeats that should follow it stop, or a release: `tui::keyboard::KeyStick`, with the
/// config's `[keyboard]` timings), and the arm driven toward the start only while it is held.
#[derive(Debug)]
pub struct HomeKey {
    held: KeyStick,
    moving: bool,
    /// Where the arm was at the last step, for the pre-flight's arm check.
    pub reading: Option<ArmReading>,
}

impl HomeKey {
    pub fn new(keyboard: &Keyboard) -> HomeKey {
        HomeKey {
            held: KeyStick::new(keyboard),
            moving: false,
            reading: None,
        }
    }

    /// A press, repeat or release of the key at `now`.
    pub fn key(&mut self, kind: KeyEventKind, now: Time) {
        self.held.key(Direction::Up, kind, now);
    }

    /// Lets go at once (Space, or leaving the screen).
    pub fn release(&mut self) {
        self.held.release_all();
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
        if !self.held.stick(now).is_neutral() && !arrived {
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

/// Shows the study screen until the experimenter chooses, here or on a console of `server`;
/// holding `h` here drives `home` toward the start pose meanwhile (only while held, under the
/// arm's safety layer).
pub fn choose(
    screen: &mut StudyScreen,
    theme: &Theme,
    keyboard: &Keyboard,
    mut home: Option<HomeArm<'_>>,
    mut server: Option<&mut Server>,
) -> Result<Decision> {
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = TerminalGuard { enhanced: false };
    let t0 = Instant::now();
    let mut key_h = HomeKey::new(keyboard);
    let mut shown: Option<StudyScreen> = None;
    loop {
        if let Some(h) = home.as_mut() {
            screen.arm = key_h.step(h, t0.elapsed());
            // The checklist follows the arm as it is brought home.
            if let (Some(list), Some(reading)) = (screen.checklist.as_mut(), &key_h.reading) {
                list.set(preflight::arm(reading));
            }
        }
        if let Some(server) = server.as_deref_mut() {
            while let Some(message) = server.try_recv() {
                let Arrival::Command(command) = message.arrival else {
                    continue;
                };
                match command {
                    ConsoleCommand::EStop => {
                        key_h.release();
                        stop_home(&mut home);
                    }
                    ConsoleCommand::ToggleBlind => screen.blind = !screen.blind,
                    ConsoleCommand::Study(step) => {
                        if let Some(decision) = console_choice(screen, step) {
                            stop_home(&mut home);
                            server.publish(Screen::Waiting("Starting…".into()));
                            return Ok(decision);
                        }
                    }
                    // A trial's commands wait for a trial.
                    _ => {}
                }
            }
            if shown.as_ref() != Some(screen) {
                server.publish(Screen::Study(Box::new(screen.clone())));
                shown = Some(screen.clone());
            }
        }
        terminal.draw(|f| screen.render(theme, f))?;
        if !crossterm::event::poll(PERIOD)? {
            continue;
        }
        let TermEvent::Key(key) = crossterm::event::read()? else {
            continue;
        };
        let now = t0.elapsed();
        if key.code == KeyCode::Char('h') && !screen.typing() {
            key_h.key(key.kind, now);
            continue;
        }
        if key.kind != KeyEventKind::Press {
            continue;
        }
        // Space stops a homing arm at once, as everywhere in lams (but in a typed reason).
        if key.code == KeyCode::Char(' ') && !screen.typing() {
            key_h.release();
            stop_home(&mut home);
            continue;
        }
        let decision = match screen.key(key) {
            StudyChoice::Nothing | StudyChoice::Home(_) => continue,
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

/// Lets the consoles' commands go: there is no trial to take them.
fn drain(server: &mut Option<&mut Server>) {
    if let Some(server) = server.as_deref_mut() {
        while server.try_recv().is_some() {}
    }
}

/// Asks the questionnaire of `task`, writing each answer as it is given, in a new file. Returns
/// false when the experimenter broke off (Ctrl-C): the answers so far are kept, and it is
/// resumed next time at its first unanswered question, the earlier answers shown and
/// changeable (as after a crash).
pub fn questionnaire(
    study: &Study,
    task: &str,
    labels: Vec<Label>,
    task_title: &str,
    theme: &Theme,
    mut server: Option<&mut Server>,
) -> Result<bool> {
    let earlier = study.answered(task);
    let mut log = study.questionnaire(task)?;
    let mut form = QuestionnaireForm::resume(task_title, labels, earlier.as_ref());
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = TerminalGuard { enhanced: false };
    // The participant may answer with the gamepad: D-pad up/down to choose, left to go back,
    // Start to confirm.
    #[cfg_attr(not(feature = "gamepad"), allow(unused_mut, unused_variables))]
    let (pad_tx, mut pad_rx) = tokio::sync::mpsc::unbounded_channel::<Input>();
    #[cfg(feature = "gamepad")]
    let _pad = spawn_pad(pad_tx);
    #[cfg(not(feature = "gamepad"))]
    drop(pad_tx);
    if let Some(server) = server.as_deref() {
        server.publish(Screen::Waiting(format!(
            "The participant is answering the questionnaire on {task_title}"
        )));
    }
    loop {
        drain(&mut server);
        terminal.draw(|f| {
            f.render_widget(ratatui::widgets::Block::new().style(theme.base()), f.area());
            form.render(theme, f, f.area())
        })?;
        let input = if let Ok(input) = pad_rx.try_recv() {
            input
        } else {
            if !crossterm::event::poll(PERIOD)? {
                continue;
            }
            let TermEvent::Key(key) = crossterm::event::read()? else {
                continue;
            };
            if key.kind != KeyEventKind::Press {
                continue;
            }
            if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
                return Ok(false);
            }
            let typing = form.current().is_none();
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
        match form.input(input) {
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
    }
}

/// Forwards the gamepad's D-pad and Start as questionnaire input until the receiver goes.
#[cfg(feature = "gamepad")]
fn spawn_pad(tx: tokio::sync::mpsc::UnboundedSender<Input>) -> Option<std::thread::JoinHandle<()>> {
    use super::gamepad::{self, PadEvent};
    use crate::core::Direction;
    let (pad_tx, mut pad_rx) = tokio::sync::mpsc::unbounded_channel();
    let pad = gamepad::spawn(pad_tx).ok()?;
    let forward = std::thread::Builder::new()
        .name("lams-questionnaire-pad".into())
        .spawn(move || {
            while let Some(ev) = pad_rx.blocking_recv() {
                let input = match ev {
                    PadEvent::DPad(Direction::Up) => Input::Up,
                    PadEvent::DPad(Direction::Down) => Input::Down,
                    PadEvent::DPad(Direction::Left) => Input::Back,
                    PadEvent::ReleaseStop => Input::Confirm,
                    _ => continue,
                };
                if tx.send(input).is_err() {
                    break;
                }
            }
        })
        .ok();
    drop(pad);
    forward
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::safety::{Safe, SafetyConfig};
    use crate::arm::sim::{SimArm, SimConfig};

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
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
