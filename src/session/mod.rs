//! The whole teleoperation logic as one deterministic state machine: events in, effects out,
//! no I/O, no async, time only from the events. The runtime, `bench` and the tests all drive
//! it the same way.

pub mod methods;

use crate::arm::{ArmCommand, ArmState};
use crate::core::learning::Learning;
use crate::core::prompt::Prompt;
use crate::core::scene::{Scene, SceneEvent};
use crate::core::selection::Prediction;
use crate::core::twist::twist_for;
use crate::core::{Action, Direction, Initiator, Mode, Speeds, Stick, StickResponse, Time, Twist};
use crate::store::config::Control;
use crate::store::task::{Task, TaskError};
use crate::tui::view::{Highlight, LinkStatus, MotionState, ObjectView, PredictorView, View};
pub use methods::{Context, Correction, Decision, ModeSwitcher, Trigger};
use serde::Serialize;
use std::time::Duration;

/// Identifies an LLM request, so its answer finds its question (and a late one is dropped).
pub type RequestId = u64;

/// How long a changed direction stays highlighted.
pub const HIGHLIGHT: Duration = Duration::from_secs(1);

/// Where a stick reading came from. Each source is watched on its own, and their pushes add.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputSource {
    Keyboard,
    Gamepad,
    Script,
}

impl InputSource {
    const ALL: [InputSource; 3] = [
        InputSource::Keyboard,
        InputSource::Gamepad,
        InputSource::Script,
    ];
    fn index(self) -> usize {
        self as usize
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Begin the trial: the method's start mode, then its task-start trigger.
    Start,
    /// The clock advanced.
    Tick(Time),
    /// A raw stick reading; sources send them continually while connected.
    Stick(InputSource, Stick),
    /// A D-pad press: cycle that direction's action.
    DPad(Direction),
    /// X: the next whole mode (Grouped Mapping).
    CycleGroup,
    EStop,
    ReleaseStop,
    InputConnected(InputSource, String),
    InputLost(InputSource, String),
    Arm(ArmState),
    ArmLost(String),
    /// The arm refused a command (it is still connected).
    ArmRefused(String),
    /// Something to tell the user (from outside the session: a file that could not be read).
    Notice(String),
    /// The experimenter's controls.
    Experimenter(Command),
    /// The answer to `Effect::Predict`: the letter probabilities, or what went wrong.
    Predicted {
        id: RequestId,
        result: Result<Prediction, String>,
    },
    /// The answer to `Effect::WriteRules`: the rule writer's text, or what went wrong.
    RulesWritten {
        id: RequestId,
        result: Result<String, String>,
    },
    Quit,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    Arm(ArmCommand),
    /// Ask the LLM for a mode; answer with `Event::Predicted` carrying the same id.
    Predict {
        id: RequestId,
        prompt: Prompt,
    },
    /// Ask the LLM to rewrite the rules; answer with `Event::RulesWritten`.
    WriteRules {
        id: RequestId,
        prompt: Prompt,
    },
    /// The answer to this request is no longer wanted.
    Cancel(RequestId),
    /// Save what the method learned (rules and examples) for this participant and task.
    SaveLearning(Learning),
    Log(LogRecord),
    Redraw,
    Quit,
}

/// Why motion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    Neutral,
    Watchdog,
    InputLost,
    EStop,
    ArmLost,
    /// The arm (or its safety layer) refused the motion.
    Refused,
    Quit,
}

/// What the session reports for the record: the runtime writes these to its log, the study
/// workflow to session files.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum LogRecord {
    TrialStart {
        at_ms: u64,
        task: String,
        layout: usize,
        trial: Option<u32>,
        method: String,
        mode: Mode,
    },
    ModeChange {
        at_ms: u64,
        directions: Vec<Direction>,
        mode: Mode,
        initiator: Initiator,
    },
    ManualSwitches {
        at_ms: u64,
        directions: Vec<Direction>,
        added: u32,
        total: u32,
    },
    Trigger {
        at_ms: u64,
        trigger: Trigger,
    },
    Grasp {
        at_ms: u64,
        object: String,
    },
    Release {
        at_ms: u64,
        object: String,
        dropped: bool,
    },
    Stop {
        at_ms: u64,
        reason: StopReason,
    },
    TaskComplete {
        at_ms: u64,
        switches: u32,
    },
    LlmRequest {
        at_ms: u64,
        id: RequestId,
        kind: RequestKind,
        prompt_hash: String,
        prompt_chars: usize,
    },
    LlmAnswer {
        at_ms: u64,
        id: RequestId,
        kind: RequestKind,
        /// A prediction: the call's own measured time. Rule writing: from asking to the
        /// answer, on the session's clock (to a control period).
        latency_ms: Option<u64>,
        tokens: Option<u32>,
        cached: bool,
        error: Option<String>,
        /// The answer's text.
        #[serde(skip_serializing_if = "Option::is_none")]
        reply: Option<String>,
        /// For mode requests: per direction, the action probabilities (`Direction::ALL` order).
        #[serde(skip_serializing_if = "Option::is_none")]
        prediction: Option<Box<Prediction>>,
    },
    RulesChanged {
        at_ms: u64,
        rules: Vec<String>,
        examples: usize,
    },
    Notice {
        at_ms: u64,
        message: String,
    },
    /// A correction the method learns from.
    Example {
        at_ms: u64,
        state: String,
        corrections: Vec<(Direction, Action)>,
    },
    /// The state at a prediction point, so other methods can be replayed on it (`lams
    /// shadow`): the arm's pose (Kinova's six numbers), its gripper, and the objects.
    State {
        at_ms: u64,
        pose: [f64; 6],
        gripper: f64,
        objects: Vec<StateObject>,
    },
    /// The stick while moving, at most ten a second.
    Stick {
        at_ms: u64,
        x: f64,
        y: f64,
    },
    TrialEnd {
        at_ms: u64,
        switches: u32,
        success: bool,
        reason: EndReason,
    },
}

/// What the experimenter can do during a trial.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The rules as edited in the rule editor; used from the next prediction on.
    SetRules(Vec<String>),
    EndTrial,
    /// The detection missed a grasp: the nearest graspable object is now held.
    MarkGrasp,
    /// The detection missed a release: the held object is let go.
    MarkRelease,
    /// Put the objects back where the layout has them.
    ResetLayout,
}

/// An object as a `state` record holds it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StateObject {
    pub name: String,
    pub pose: [f64; 6],
    pub held: bool,
    pub dropped: bool,
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndReason {
    TaskComplete,
    Experimenter,
    Quit,
}

/// Stick records are written at most this often while moving.
const STICK_LOG_PERIOD: Duration = Duration::from_millis(100);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RequestKind {
    Mode,
    Rules,
}

/// A mode request in flight, or an answer waiting for the pause mark.
#[derive(Debug, Clone)]
struct PendingMode {
    id: Option<RequestId>,
    /// The answer is applied no earlier than this (the pause mark, when prefetching).
    apply_at: Time,
    /// A method that answered at once (from its cache, say).
    decided: Option<Decision>,
    answer: Option<Prediction>,
}

/// Everything a session needs besides its method.
#[derive(Debug, Clone)]
pub struct Setup {
    pub task: Task,
    pub layout: usize,
    pub trial: Option<u32>,
    /// The arm's name, e.g. "simulated Gen3".
    pub arm: String,
    pub control: Control,
    pub stick: StickResponse,
    pub speeds: Speeds,
    /// Where the LLM predictor runs, or why there is none (shown on screen).
    pub predictor: String,
}

impl Setup {
    /// A setup for `task` and `layout` with `config`'s control, stick and speeds, no trial
    /// number, and the simulated arm's name.
    pub fn new(task: Task, layout: usize, config: &crate::store::config::Config) -> Setup {
        Setup {
            task,
            layout,
            trial: None,
            arm: "simulated Gen3".into(),
            control: config.control,
            stick: config.stick,
            speeds: config.speeds,
            predictor: "none".into(),
        }
    }
}

pub struct Session {
    setup: Setup,
    scene: Scene,
    switcher: Box<dyn ModeSwitcher>,
    now: Time,
    started: bool,
    /// The mode the arm is driven with.
    mode: Mode,
    /// The mode as the method last set it (or as the last counted correction left it): the
    /// reference for counting manual switches.
    committed: Mode,
    highlights: [Option<Highlight>; 4],
    switches: u32,
    /// The latest shaped reading of each source, with its arrival time.
    readings: [Option<(Stick, Time)>; 3],
    inputs: Vec<(InputSource, String)>,
    /// The stick as it drives the arm (neutral while motion is inhibited).
    effective: Stick,
    moving: bool,
    motion: MotionState,
    estop: bool,
    /// After a safety stop the stick must come back to neutral before it moves the arm again.
    rearm: bool,
    /// When the stick returned to neutral after a movement, until the pause trigger fires.
    neutral_since: Option<Time>,
    /// D-pad presses since the last movement: the user is adjusting by hand.
    adjusting: bool,
    dpad_last: [Option<Time>; 4],
    last_executed: [Option<Action>; 4],
    arm: Option<ArmState>,
    link: LinkStatus,
    success: bool,
    message: Option<String>,
    next_request: RequestId,
    pending_mode: Option<PendingMode>,
    /// The rule-writing request in flight, and when it was asked.
    pending_rules: Option<(RequestId, Time)>,
    predictor: PredictorView,
    /// The last refusal told, so a refusal repeated every tick is told once.
    last_refusal: Option<String>,
    last_stick_log: Option<Time>,
    ended: bool,
    /// How many of the method's examples the log has seen.
    examples_logged: Option<usize>,
}

/// The method's view of the session, borrowing fields one by one so the method itself can be
/// borrowed mutably beside it.
macro_rules! context {
    ($s:ident) => {
        Context {
            now: $s.now,
            task: &$s.setup.task,
            scene: &$s.scene,
            arm: $s.arm.as_ref(),
            mode: &$s.mode,
            last_executed: &$s.last_executed,
        }
    };
}

fn ms(t: Time) -> u64 {
    t.as_millis() as u64
}

impl Session {
    pub fn new(setup: Setup, switcher: Box<dyn ModeSwitcher>) -> Result<Session, TaskError> {
        let scene = setup.task.scene(setup.layout)?;
        let mode = switcher.start_mode();
        Ok(Session {
            setup,
            scene,
            switcher,
            now: Duration::ZERO,
            started: false,
            mode,
            committed: mode,
            highlights: [None; 4],
            switches: 0,
            readings: [None; 3],
            inputs: Vec::new(),
            effective: Stick::NEUTRAL,
            moving: false,
            motion: MotionState::Idle,
            estop: false,
            rearm: false,
            neutral_since: None,
            adjusting: false,
            dpad_last: [None; 4],
            last_executed: [None; 4],
            arm: None,
            link: LinkStatus::Connecting,
            success: false,
            message: None,
            next_request: 1,
            pending_mode: None,
            pending_rules: None,
            predictor: PredictorView::default(),
            last_refusal: None,
            last_stick_log: None,
            ended: false,
            examples_logged: None,
        })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }
    pub fn switches(&self) -> u32 {
        self.switches
    }
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
    pub fn now(&self) -> Time {
        self.now
    }
    pub fn motion(&self) -> MotionState {
        self.motion
    }
    pub fn is_moving(&self) -> bool {
        self.moving
    }
    pub fn success(&self) -> bool {
        self.success
    }
    pub fn task(&self) -> &Task {
        &self.setup.task
    }
    pub fn arm_state(&self) -> Option<&ArmState> {
        self.arm.as_ref()
    }
    pub fn method(&self) -> &'static str {
        self.switcher.name()
    }

    pub fn handle(&mut self, event: Event) -> Vec<Effect> {
        let mut fx = Vec::new();
        match event {
            Event::Start => self.start(&mut fx),
            Event::Tick(t) => self.tick(t, &mut fx),
            Event::Stick(source, raw) => {
                let shaped = self.setup.stick.shape(raw);
                self.readings[source.index()] = Some((shaped, self.now));
                // Only a real neutral reading re-arms motion after a safety stop: a source
                // that fell silent is not a stick let go.
                if self.rearm && !self.estop && self.combined().is_neutral() {
                    self.rearm = false;
                }
                self.drive(&mut fx, false);
            }
            Event::DPad(d) => self.dpad(d, &mut fx),
            Event::CycleGroup => self.cycle(&mut fx),
            Event::EStop => {
                self.estop = true;
                self.drop_pending_mode(&mut fx);
                self.halt(StopReason::EStop, &mut fx);
                fx.push(Effect::Arm(ArmCommand::EmergencyStop));
                self.notice("EMERGENCY STOP: press Enter (or Start) to release", &mut fx);
            }
            Event::ReleaseStop => {
                let faults = self.arm.as_ref().is_some_and(|a| !a.faults.is_empty());
                if faults && !self.estop {
                    // Clearing the arm's faults is an explicit act of the experimenter.
                    fx.push(Effect::Arm(ArmCommand::ClearFaults));
                    self.rearm = true;
                    self.notice(
                        "Faults cleared: let go of the stick, then push it to move",
                        &mut fx,
                    );
                }
                if self.estop {
                    self.estop = false;
                    self.rearm = true;
                    self.motion = MotionState::Idle;
                    fx.push(Effect::Arm(ArmCommand::ClearFaults));
                    self.notice(
                        "Stop released: let go of the stick, then push it to move",
                        &mut fx,
                    );
                }
            }
            Event::InputConnected(source, name) => {
                if !self.inputs.iter().any(|(s, n)| *s == source && *n == name) {
                    self.inputs.push((source, name.clone()));
                }
                self.notice(&format!("Input connected: {name}"), &mut fx);
            }
            Event::InputLost(source, name) => {
                self.inputs.retain(|(s, n)| !(*s == source && *n == name));
                self.readings[source.index()] = None;
                if self.moving {
                    self.halt(StopReason::InputLost, &mut fx);
                }
                self.rearm = true;
                self.notice(&format!("Input lost: {name}; the arm was stopped"), &mut fx);
            }
            Event::Arm(state) => self.on_arm(state, &mut fx),
            Event::ArmLost(reason) => {
                if self.moving {
                    self.halt(StopReason::ArmLost, &mut fx);
                }
                self.rearm = true;
                // A backend reports a lost link on every call while it lasts: tell once.
                let lost = LinkStatus::Lost(reason.clone());
                if self.link != lost {
                    self.link = lost;
                    self.notice(&format!("Arm link lost: {reason}"), &mut fx);
                }
            }
            Event::Notice(message) => self.notice(&message, &mut fx),
            Event::Predicted { id, result } => self.on_predicted(id, result, &mut fx),
            Event::RulesWritten { id, result } => self.on_rules_written(id, result, &mut fx),
            Event::ArmRefused(reason) => {
                if self.moving {
                    self.halt(StopReason::Refused, &mut fx);
                    self.rearm = true;
                }
                // Refused on every tick while it lasts: tell once.
                if self.last_refusal.as_deref() != Some(reason.as_str()) {
                    self.notice(&format!("The arm refused a command: {reason}"), &mut fx);
                    self.last_refusal = Some(reason);
                }
            }
            Event::Experimenter(command) => self.experimenter(command, &mut fx),
            Event::Quit => {
                self.halt(StopReason::Quit, &mut fx);
                // Stop even when not moving: quitting must leave the arm still.
                if !fx.contains(&Effect::Arm(ArmCommand::Stop)) {
                    fx.push(Effect::Arm(ArmCommand::Stop));
                }
                self.end_trial(EndReason::Quit, &mut fx);
                fx.push(Effect::Quit);
            }
        }
        fx
    }

    fn start(&mut self, fx: &mut Vec<Effect>) {
        if self.started {
            return;
        }
        self.started = true;
        let mode = self.switcher.start_mode();
        self.mode = mode;
        self.committed = mode;
        fx.push(Effect::Log(LogRecord::TrialStart {
            at_ms: ms(self.now),
            task: self.setup.task.name.clone(),
            layout: self.setup.layout,
            trial: self.setup.trial,
            method: self.switcher.name().to_string(),
            mode,
        }));
        self.trigger(Trigger::TaskStart, fx);
        fx.push(Effect::Redraw);
    }

    fn tick(&mut self, t: Time, fx: &mut Vec<Effect>) {
        let had_highlight = self
            .highlights
            .iter()
            .flatten()
            .any(|h| self.now.saturating_sub(h.at) < HIGHLIGHT);
        self.now = self.now.max(t);
        let watchdog = self.setup.control.watchdog();
        let mut tripped = false;
        for r in self.readings.iter_mut() {
            if let Some((stick, at)) = *r
                && self.now.saturating_sub(at) > watchdog
            {
                // A stale push is a fault; a stale neutral reading just means a quiet source.
                tripped |= !stick.is_neutral();
                *r = None;
            }
        }
        if tripped && self.moving {
            self.halt(StopReason::Watchdog, fx);
            self.rearm = true;
            self.notice("No fresh stick command: the arm was stopped", fx);
        }
        self.drive(fx, true);
        if !self.moving
            && !self.adjusting
            && let Some(since) = self.neutral_since
        {
            let pause = self.setup.control.pause();
            let prefetch = self.setup.control.prefetch && self.switcher.prefetches();
            // With prefetch the stick at rest freezes the state, so the method is asked right
            // after a short settle and its answer waits for the pause mark.
            let ask_at = if prefetch {
                self.setup.control.prefetch_settle().min(pause)
            } else {
                pause
            };
            if self.now.saturating_sub(since) >= ask_at {
                self.neutral_since = None;
                self.trigger_at(Trigger::Pause, since + pause, fx);
            }
        }
        self.apply_due(fx);
        let has_highlight = self
            .highlights
            .iter()
            .flatten()
            .any(|h| self.now.saturating_sub(h.at) < HIGHLIGHT);
        if had_highlight || has_highlight {
            fx.push(Effect::Redraw);
        }
    }

    /// The sum of all fresh sources' pushes.
    fn combined(&self) -> Stick {
        let (x, y) = self
            .readings
            .iter()
            .flatten()
            .fold((0.0, 0.0), |(x, y), (s, _)| (x + s.x, y + s.y));
        Stick::new(x, y)
    }

    /// Turns the current stick into arm commands. On ticks a moving arm gets its command again,
    /// so the arm side always has a fresh one; on readings only starts and stops are sent.
    fn drive(&mut self, fx: &mut Vec<Effect>, on_tick: bool) {
        let stick = self.combined();
        let inhibited = self.estop || self.rearm || !self.started;
        let effective = if inhibited { Stick::NEUTRAL } else { stick };
        let was_moving = self.moving;
        if effective.is_neutral() {
            if was_moving {
                self.halt(StopReason::Neutral, fx);
            }
            self.effective = effective;
            return;
        }
        if !was_moving {
            self.last_refusal = None;
            // Moving leaves the state a request was about.
            self.drop_pending_mode(fx);
            self.commit_corrections(fx);
            self.moving = true;
            self.neutral_since = None;
            self.adjusting = false;
            self.motion = MotionState::Moving;
        }
        for (d, _) in effective.pushed() {
            if let Some(a) = self.mode.get(d) {
                self.last_executed[d.index()] = Some(a);
            }
        }
        let changed = effective != self.effective;
        self.effective = effective;
        if self
            .last_stick_log
            .is_none_or(|t| self.now.saturating_sub(t) >= STICK_LOG_PERIOD)
        {
            self.last_stick_log = Some(self.now);
            fx.push(Effect::Log(LogRecord::Stick {
                at_ms: ms(self.now),
                x: effective.x,
                y: effective.y,
            }));
        }
        if on_tick || !was_moving || changed {
            let twist = twist_for(&self.mode, effective, &self.setup.speeds);
            fx.push(Effect::Arm(ArmCommand::Move(twist)));
        }
        if !was_moving || changed {
            fx.push(Effect::Redraw);
        }
    }

    /// Ends motion: a zero twist, then Stop.
    fn halt(&mut self, reason: StopReason, fx: &mut Vec<Effect>) {
        let was_moving = self.moving;
        self.moving = false;
        self.effective = Stick::NEUTRAL;
        if was_moving || reason != StopReason::Neutral {
            fx.push(Effect::Arm(ArmCommand::Move(Twist::ZERO)));
            fx.push(Effect::Arm(ArmCommand::Stop));
            fx.push(Effect::Log(LogRecord::Stop {
                at_ms: ms(self.now),
                reason,
            }));
        }
        if was_moving && reason == StopReason::Neutral {
            self.neutral_since = Some(self.now);
        }
        self.motion = match reason {
            StopReason::Neutral | StopReason::Quit | StopReason::ArmLost | StopReason::Refused => {
                MotionState::Idle
            }
            StopReason::Watchdog => MotionState::Watchdog,
            StopReason::InputLost => MotionState::InputLost,
            StopReason::EStop => MotionState::EStop,
        };
        fx.push(Effect::Redraw);
    }

    fn dpad(&mut self, d: Direction, fx: &mut Vec<Effect>) {
        if !self.switcher.uses_dpad() {
            self.notice(
                &format!(
                    "The D-pad is not used with {}: press X to change mode",
                    self.switcher.name()
                ),
                fx,
            );
            return;
        }
        let debounce = self.setup.control.dpad_debounce();
        if let Some(last) = self.dpad_last[d.index()]
            && self.now.saturating_sub(last) < debounce
        {
            return;
        }
        self.dpad_last[d.index()] = Some(self.now);
        self.mode = self.mode.cycled(d);
        self.highlights[d.index()] = Some(Highlight {
            initiator: Initiator::Manual,
            at: self.now,
        });
        self.adjusting = true;
        self.drop_pending_mode(fx);
        self.neutral_since = None;
        fx.push(Effect::Log(LogRecord::ModeChange {
            at_ms: ms(self.now),
            directions: vec![d],
            mode: self.mode,
            initiator: Initiator::Manual,
        }));
        if self.moving {
            // The change is in use at once: it counts now, and the twist follows it.
            self.commit_corrections(fx);
            let twist = twist_for(&self.mode, self.effective, &self.setup.speeds);
            fx.push(Effect::Arm(ArmCommand::Move(twist)));
        }
        fx.push(Effect::Redraw);
    }

    fn cycle(&mut self, fx: &mut Vec<Effect>) {
        let Some(next) = self.switcher.on_cycle(&self.mode) else {
            self.notice(
                &format!(
                    "X changes modes only in Grouped Mapping (method: {})",
                    self.switcher.name()
                ),
                fx,
            );
            return;
        };
        let directions = next.changed_directions(&self.mode);
        self.switches += 1;
        fx.push(Effect::Log(LogRecord::ManualSwitches {
            at_ms: ms(self.now),
            directions: directions.clone(),
            added: 1,
            total: self.switches,
        }));
        self.set_mode(next, [Initiator::Grouped; 4], fx);
        if self.moving {
            let twist = twist_for(&self.mode, self.effective, &self.setup.speeds);
            fx.push(Effect::Arm(ArmCommand::Move(twist)));
        }
    }

    /// Counts the directions the user changed away from the method's mode (several presses
    /// on one direction count once) and hands the correction to the method.
    fn commit_corrections(&mut self, fx: &mut Vec<Effect>) {
        let directions = self.mode.changed_directions(&self.committed);
        if directions.is_empty() {
            return;
        }
        let added = directions.len() as u32;
        self.switches += added;
        fx.push(Effect::Log(LogRecord::ManualSwitches {
            at_ms: ms(self.now),
            directions: directions.clone(),
            added,
            total: self.switches,
        }));
        let correction = Correction {
            before: self.committed,
            after: self.mode,
            changed: directions.iter().map(|d| (*d, self.mode.get(*d))).collect(),
        };
        self.committed = self.mode;
        let decision = self.switcher.on_correction(&context!(self), &correction);
        self.apply(decision, fx);
        self.save_learning(fx);
    }

    fn trigger(&mut self, trigger: Trigger, fx: &mut Vec<Effect>) {
        self.trigger_at(trigger, self.now, fx);
    }

    /// Asks the method at `trigger`; whatever it decides takes effect no earlier than
    /// `apply_at`. A new trigger supersedes a request still out.
    fn trigger_at(&mut self, trigger: Trigger, apply_at: Time, fx: &mut Vec<Effect>) {
        fx.push(Effect::Log(LogRecord::Trigger {
            at_ms: ms(self.now),
            trigger: trigger.clone(),
        }));
        let pose = self.arm.as_ref().map_or(self.setup.task.start, |a| a.pose);
        fx.push(Effect::Log(LogRecord::State {
            at_ms: ms(self.now),
            pose: pose.to_kinova(),
            gripper: self
                .arm
                .as_ref()
                .map_or(self.setup.task.start_gripper, |a| a.gripper),
            objects: self
                .scene
                .objects()
                .iter()
                .map(|o| StateObject {
                    name: o.name.clone(),
                    pose: o.pose.to_kinova(),
                    held: o.held,
                    dropped: o.dropped,
                })
                .collect(),
        }));
        self.drop_pending_mode(fx);
        let decision = self.switcher.on_trigger(&context!(self), &trigger);
        match decision {
            Decision::Keep => {}
            Decision::Ask(prompt) => {
                let id = self.request(RequestKind::Mode, &prompt, fx);
                fx.push(Effect::Predict { id, prompt });
                self.pending_mode = Some(PendingMode {
                    id: Some(id),
                    apply_at,
                    decided: None,
                    answer: None,
                });
                self.predictor.querying_since = Some(self.now);
                fx.push(Effect::Redraw);
            }
            d @ Decision::Switch { .. } if apply_at > self.now => {
                self.pending_mode = Some(PendingMode {
                    id: None,
                    apply_at,
                    decided: Some(d),
                    answer: None,
                });
            }
            other => self.apply(other, fx),
        }
    }

    fn request(&mut self, kind: RequestKind, prompt: &Prompt, fx: &mut Vec<Effect>) -> RequestId {
        let id = self.next_request;
        self.next_request += 1;
        self.predictor.calls += 1;
        fx.push(Effect::Log(LogRecord::LlmRequest {
            at_ms: ms(self.now),
            id,
            kind,
            prompt_hash: format!("{:016x}", prompt.hash()),
            prompt_chars: prompt.len(),
        }));
        id
    }

    /// The state the request was about is gone (the user moved, adjusted by hand, or a new
    /// trigger came): its answer must not be applied.
    fn drop_pending_mode(&mut self, fx: &mut Vec<Effect>) {
        if let Some(p) = self.pending_mode.take() {
            if let Some(id) = p.id
                && p.answer.is_none()
            {
                fx.push(Effect::Cancel(id));
            }
            self.predictor.querying_since = None;
            fx.push(Effect::Redraw);
        }
    }

    fn on_predicted(
        &mut self,
        id: RequestId,
        result: Result<Prediction, String>,
        fx: &mut Vec<Effect>,
    ) {
        let current = self
            .pending_mode
            .as_ref()
            .is_some_and(|p| p.id == Some(id) && p.answer.is_none());
        let latency = result.as_ref().ok().map(|p| p.latency);
        fx.push(Effect::Log(LogRecord::LlmAnswer {
            at_ms: ms(self.now),
            id,
            kind: RequestKind::Mode,
            latency_ms: latency.map(|l| l.as_millis() as u64),
            tokens: result.as_ref().ok().and_then(|p| p.tokens),
            cached: result.as_ref().is_ok_and(|p| p.cached),
            error: result.as_ref().err().cloned(),
            reply: result.as_ref().ok().map(|p| p.reply.clone()),
            prediction: result.as_ref().ok().cloned().map(Box::new),
        }));
        if !current {
            // An answer for a state the user has since left.
            return;
        }
        self.predictor.querying_since = None;
        if let Some(l) = latency {
            self.predictor.last_latency = Some(l);
        }
        match result {
            Err(e) => {
                self.pending_mode = None;
                self.predictor.last_error = Some(e.clone());
                self.notice(&format!("Prediction failed, mode unchanged: {e}"), fx);
            }
            Ok(prediction) => {
                self.predictor.unread = Direction::ALL
                    .into_iter()
                    .filter(|d| prediction.errors[d.index()].is_some())
                    .collect();
                self.predictor.last_error = prediction.errors.iter().flatten().next().cloned();
                if let Some(p) = self.pending_mode.as_mut() {
                    p.answer = Some(prediction);
                }
                self.apply_due(fx);
            }
        }
        fx.push(Effect::Redraw);
    }

    /// Applies a pending answer once its time has come and the stick is at rest.
    fn apply_due(&mut self, fx: &mut Vec<Effect>) {
        let due = self.pending_mode.as_ref().is_some_and(|p| {
            self.now >= p.apply_at
                && (p.decided.is_some() || p.answer.is_some())
                && !self.moving
                && !self.adjusting
        });
        if !due {
            return;
        }
        let Some(p) = self.pending_mode.take() else {
            return;
        };
        let decision = match (p.decided, p.answer) {
            (Some(d), _) => d,
            (None, Some(prediction)) => self.switcher.on_prediction(&context!(self), &prediction),
            (None, None) => Decision::Keep,
        };
        self.apply(decision, fx);
    }

    fn on_rules_written(
        &mut self,
        id: RequestId,
        result: Result<String, String>,
        fx: &mut Vec<Effect>,
    ) {
        let asked = self.pending_rules.filter(|(p, _)| *p == id).map(|(_, t)| t);
        fx.push(Effect::Log(LogRecord::LlmAnswer {
            at_ms: ms(self.now),
            id,
            kind: RequestKind::Rules,
            latency_ms: asked.map(|t| ms(self.now.saturating_sub(t))),
            tokens: None,
            cached: false,
            error: result.as_ref().err().cloned(),
            reply: result.as_ref().ok().cloned(),
            prediction: None,
        }));
        if asked.is_none() {
            return;
        }
        self.pending_rules = None;
        let outcome = match result {
            Ok(text) => self.switcher.on_rules_written(&context!(self), &text),
            Err(e) => Err(e),
        };
        if let Err(e) = outcome {
            self.predictor.last_error = Some(format!("rule writing: {e}"));
            self.notice(&format!("Rule writing failed, rules unchanged: {e}"), fx);
        }
        self.save_learning(fx);
        fx.push(Effect::Redraw);
    }

    fn save_learning(&mut self, fx: &mut Vec<Effect>) {
        if let Some(learning) = self.switcher.take_learning() {
            // New examples go to the record one by one; the examples before this trial are in
            // the learning file already.
            let known = self
                .examples_logged
                .unwrap_or(learning.examples.len().saturating_sub(1));
            for example in learning.examples.iter().skip(known) {
                fx.push(Effect::Log(LogRecord::Example {
                    at_ms: ms(self.now),
                    state: example.state.clone(),
                    corrections: example.corrections.clone(),
                }));
            }
            self.examples_logged = Some(learning.examples.len());
            fx.push(Effect::Log(LogRecord::RulesChanged {
                at_ms: ms(self.now),
                rules: learning.rules.clone(),
                examples: learning.examples.len(),
            }));
            fx.push(Effect::SaveLearning(learning));
        }
    }

    fn apply(&mut self, decision: Decision, fx: &mut Vec<Effect>) {
        match decision {
            Decision::Keep => {}
            Decision::Switch { mode, initiators } => {
                self.set_mode(mode, initiators, fx);
                if initiators.iter().all(|i| !i.is_user()) {
                    // A new automatic mode: what the user did before no longer counts as "just
                    // executed".
                    self.last_executed = [None; 4];
                }
            }
            Decision::Ask(prompt) => {
                // Asked outside a trigger (after a correction, say): applied when it comes.
                self.drop_pending_mode(fx);
                let id = self.request(RequestKind::Mode, &prompt, fx);
                fx.push(Effect::Predict { id, prompt });
                self.pending_mode = Some(PendingMode {
                    id: Some(id),
                    apply_at: self.now,
                    decided: None,
                    answer: None,
                });
                self.predictor.querying_since = Some(self.now);
            }
            Decision::WriteRules(prompt) => {
                if let Some((old, _)) = self.pending_rules.take() {
                    // The new prompt holds every example, the old one's among them.
                    fx.push(Effect::Cancel(old));
                }
                let id = self.request(RequestKind::Rules, &prompt, fx);
                fx.push(Effect::WriteRules { id, prompt });
                self.pending_rules = Some((id, self.now));
            }
        }
    }

    fn set_mode(&mut self, mode: Mode, initiators: [Initiator; 4], fx: &mut Vec<Effect>) {
        let directions = mode.changed_directions(&self.mode);
        self.mode = mode;
        self.committed = mode;
        if directions.is_empty() {
            return;
        }
        for d in &directions {
            self.highlights[d.index()] = Some(Highlight {
                initiator: initiators[d.index()],
                at: self.now,
            });
        }
        // One record per initiator, so the log says who changed what.
        let mut by: Vec<(Initiator, Vec<Direction>)> = Vec::new();
        for d in &directions {
            let i = initiators[d.index()];
            match by.iter_mut().find(|(x, _)| *x == i) {
                Some((_, ds)) => ds.push(*d),
                None => by.push((i, vec![*d])),
            }
        }
        for (initiator, directions) in by {
            fx.push(Effect::Log(LogRecord::ModeChange {
                at_ms: ms(self.now),
                directions,
                mode,
                initiator,
            }));
        }
        fx.push(Effect::Redraw);
    }

    fn on_arm(&mut self, state: ArmState, fx: &mut Vec<Effect>) {
        if self.link != LinkStatus::Connected {
            self.link = LinkStatus::Connected;
            fx.push(Effect::Redraw);
        }
        if state.faults.iter().any(|f| f.contains("emergency")) && !self.estop {
            // Stopped on the arm's side (its own e-stop button): latch here too.
            self.estop = true;
            self.halt(StopReason::EStop, fx);
            self.notice("The arm reports an emergency stop", fx);
        }
        let changed = self
            .arm
            .as_ref()
            .is_none_or(|a| a.pose != state.pose || a.gripper != state.gripper);
        for ev in self.scene.update(&state.pose, state.gripper) {
            self.scene_event(ev, fx);
        }
        self.arm = Some(state);
        self.check_success(fx);
        if changed {
            fx.push(Effect::Redraw);
        }
    }

    /// A grasp or a release: logged, told, and a trigger for the method.
    fn scene_event(&mut self, ev: SceneEvent, fx: &mut Vec<Effect>) {
        match ev {
            SceneEvent::Grasped { object } => {
                fx.push(Effect::Log(LogRecord::Grasp {
                    at_ms: ms(self.now),
                    object: object.clone(),
                }));
                self.notice(&format!("Holding the {object}"), fx);
                self.trigger(Trigger::Grasp { object }, fx);
            }
            SceneEvent::Released { object, dropped } => {
                fx.push(Effect::Log(LogRecord::Release {
                    at_ms: ms(self.now),
                    object: object.clone(),
                    dropped,
                }));
                let what = if dropped { "Dropped" } else { "Released" };
                self.notice(&format!("{what} the {object}"), fx);
                self.trigger(Trigger::Release { object, dropped }, fx);
            }
        }
    }

    fn check_success(&mut self, fx: &mut Vec<Effect>) {
        let success = self.scene.success(&self.setup.task.success);
        if success && !self.success {
            fx.push(Effect::Log(LogRecord::TaskComplete {
                at_ms: ms(self.now),
                switches: self.switches,
            }));
            self.notice("Task complete", fx);
        }
        self.success = success;
    }

    fn experimenter(&mut self, command: Command, fx: &mut Vec<Effect>) {
        match command {
            Command::EndTrial => {
                if self.moving {
                    self.halt(StopReason::Quit, fx);
                }
                self.end_trial(EndReason::Experimenter, fx)
            }
            Command::MarkGrasp | Command::MarkRelease => {
                let pose = self.arm.as_ref().map_or(self.setup.task.start, |a| a.pose);
                let event = match command {
                    Command::MarkGrasp => self.scene.mark_grasp(&pose),
                    _ => self.scene.mark_release(),
                };
                match event {
                    Some(e) => {
                        self.notice("Marked by the experimenter", fx);
                        self.scene_event(e, fx);
                        self.check_success(fx);
                    }
                    None => self.notice(
                        if command == Command::MarkGrasp {
                            "Nothing to mark: an object is already held"
                        } else {
                            "Nothing to mark: no object is held"
                        },
                        fx,
                    ),
                }
            }
            Command::SetRules(rules) => {
                if self.switcher.set_rules(rules) {
                    self.notice("Rules saved; the next prediction uses them", fx);
                    self.save_learning(fx);
                } else {
                    self.notice(
                        &format!("The {} method has no rules to edit", self.switcher.name()),
                        fx,
                    );
                }
            }
            Command::ResetLayout => {
                self.scene.reset();
                self.success = false;
                self.notice("Layout reset: the objects are back in place", fx);
            }
        }
    }

    /// Writes the trial's end, once.
    fn end_trial(&mut self, reason: EndReason, fx: &mut Vec<Effect>) {
        if self.ended || !self.started {
            return;
        }
        self.ended = true;
        fx.push(Effect::Log(LogRecord::TrialEnd {
            at_ms: ms(self.now),
            switches: self.switches,
            success: self.success,
            reason,
        }));
        if reason == EndReason::Experimenter {
            self.notice("Trial ended", fx);
        }
    }

    pub fn ended(&self) -> bool {
        self.ended
    }

    /// The examples the method learned from (for the rule editor).
    pub fn examples(&self) -> Vec<crate::core::learning::Example> {
        self.switcher.examples()
    }

    /// The method's rules as stored, in their own order (for the rule editor).
    pub fn stored_rules(&self) -> Vec<String> {
        self.switcher.stored_rules()
    }

    pub fn started(&self) -> bool {
        self.started
    }

    fn notice(&mut self, message: &str, fx: &mut Vec<Effect>) {
        self.message = Some(message.to_string());
        fx.push(Effect::Log(LogRecord::Notice {
            at_ms: ms(self.now),
            message: message.to_string(),
        }));
        fx.push(Effect::Redraw);
    }

    /// What the screen shows. The runtime adds what only it knows (the help overlay).
    pub fn view(&self) -> View {
        let pending = Direction::ALL.map(|d| self.mode.get(d) != self.committed.get(d));
        let pose = self.arm.as_ref().map_or(self.setup.task.start, |a| a.pose);
        View {
            now: self.now,
            task: self.setup.task.title.clone(),
            layout: self.setup.layout,
            trial: self.setup.trial,
            method: self.switcher.name().to_string(),
            mode: self.mode,
            highlights: self
                .highlights
                .map(|h| h.filter(|h| self.now.saturating_sub(h.at) < HIGHLIGHT)),
            pending,
            pushed: self.effective.per_direction(),
            switches: self.switches,
            held: self.scene.held().map(|o| o.name.clone()),
            pose: pose.to_kinova(),
            gripper: self
                .arm
                .as_ref()
                .map_or(self.setup.task.start_gripper, |a| a.gripper),
            motion: self.motion,
            arm: self.setup.arm.clone(),
            link: self.link.clone(),
            inputs: InputSource::ALL
                .iter()
                .flat_map(|s| {
                    self.inputs
                        .iter()
                        .filter(move |(src, _)| src == s)
                        .map(|(_, n)| n.clone())
                })
                .collect(),
            rules: self.switcher.rules(),
            success: self.success,
            message: self.message.clone(),
            help: false,
            faults: self
                .arm
                .as_ref()
                .map(|a| a.faults.clone())
                .unwrap_or_default(),
            objects: self
                .scene
                .objects()
                .iter()
                .map(|o| {
                    let p = o.pose.position_cm();
                    ObjectView {
                        name: o.name.clone(),
                        x: p.x,
                        y: p.y,
                        held: o.held,
                    }
                })
                .collect(),
            heading: {
                let z = pose.tool_axis(2);
                [z.x, z.y]
            },
            predictor: self.switcher.prefetches_or_asks().then(|| PredictorView {
                endpoint: self.setup.predictor.clone(),
                ..self.predictor.clone()
            }),
        }
    }
}
