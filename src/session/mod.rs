//! The whole teleoperation logic as one deterministic state machine: events in, effects out,
//! no I/O, no async, time only from the events. The runtime, `bench` and the tests all drive
//! it the same way.
//!
//! This file has the session's state, the dispatch of events (`handle`) and the accessors; the
//! rest is spread by concern: `motion` (stick to twist and every way motion ends), `switching`
//! (the D-pad, X and the manual-switch count), `asking` (triggers, LLM requests and answers,
//! learning), `shadow` (other methods run beside the live one, and how their corrections are
//! counted), `view` (the view model). `event` and `record` are the types in and out.

/// The method's view of the session, borrowing fields one by one so the method itself can be
/// borrowed mutably beside it. (Defined before the modules below, which use it.)
macro_rules! context {
    ($s:ident) => {
        $crate::session::methods::Context {
            now: $s.now,
            task: &$s.setup.task,
            scene: &$s.scene,
            arm: $s.arm.as_ref(),
            mode: &$s.mode,
            last_executed: &$s.last_executed,
        }
    };
}

mod asking;
pub mod event;
pub mod methods;
mod motion;
pub mod record;
pub mod settings;
pub mod shadow;
mod switching;
pub mod view;

pub use event::{Command, Effect, Event, InputSource, LlmFailure, LlmFailureKind, RequestId};
pub use methods::{Context, Correction, Decision, Method, ModeSwitcher, Trigger};
pub use record::{EndReason, LogRecord, RequestKind, StateObject, StopReason};
pub use settings::{Control, Settings, Setup};
pub use view::HIGHLIGHT;

use crate::arm::ArmState;
use crate::core::scene::{Scene, SceneEvent};
use crate::core::task::{Task, TaskError};
use crate::core::{Action, Mode, Stick, Time};
use asking::PendingMode;
pub use asking::{MARK_TOLERANCE, MarkCounts};
use std::time::Duration;
use view::{Highlight, LinkStatus, MotionState, Notice, NoticeKind, PredictorView};

/// A trial starting with the arm further than this from the task's start pose (position, cm;
/// orientation, degrees) is worth a word to the experimenter: the study's layouts are measured
/// from that pose.
const FAR_FROM_START_CM: f64 = 5.0;
const FAR_FROM_START_DEG: f64 = 20.0;

pub struct Session {
    setup: Setup,
    scene: Scene,
    switcher: Box<dyn ModeSwitcher>,
    now: Time,
    started: bool,
    /// Start was asked for before the arm's first reading: it happens with that reading.
    start_pending: bool,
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
    /// A grasp or release that came while moving: asked when the stick comes to rest, in place
    /// of that rest's pause trigger.
    rest_trigger: Option<Trigger>,
    /// D-pad presses since the last movement: the user is adjusting by hand.
    adjusting: bool,
    dpad_last: [Option<Time>; 4],
    last_executed: [Option<Action>; 4],
    /// The directions pushed in the current movement, or in the last one while at rest: the
    /// ones an early switch leaves to the pause mark.
    driven: [bool; 4],
    arm: Option<ArmState>,
    link: LinkStatus,
    success: bool,
    message: Option<Notice>,
    /// The last notice the participant may read, as they read it.
    participant_message: Option<Notice>,
    next_request: RequestId,
    pending_mode: Option<PendingMode>,
    marks: MarkCounts,
    /// The rule-writing request in flight, and when it was asked.
    pending_rules: Option<(RequestId, Time)>,
    predictor: PredictorView,
    /// The last refusal told, so a refusal repeated every tick is told once.
    last_refusal: Option<String>,
    last_stick_log: Option<Time>,
    ended: bool,
    /// How many of the method's examples the log has seen.
    examples_logged: Option<usize>,
    /// The hash of the prompt prefix the server was last sent (by a prediction or
    /// [`Effect::Warm`]): a new prefix is sent ahead of the next prediction.
    warmed: Option<u64>,
    /// The shadow methods beside the live one (none unless asked for).
    shadows: Vec<shadow::LiveShadow>,
    next_shadow_request: RequestId,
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
            start_pending: false,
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
            rest_trigger: None,
            adjusting: false,
            dpad_last: [None; 4],
            last_executed: [None; 4],
            driven: [false; 4],
            arm: None,
            link: LinkStatus::Connecting,
            success: false,
            message: None,
            participant_message: None,
            next_request: 1,
            pending_mode: None,
            marks: MarkCounts::default(),
            pending_rules: None,
            predictor: PredictorView::default(),
            last_refusal: None,
            last_stick_log: None,
            ended: false,
            examples_logged: None,
            warmed: None,
            shadows: Vec::new(),
            next_shadow_request: 1,
        })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }
    pub fn switches(&self) -> u32 {
        self.switches
    }
    /// The pause marks reached with a prediction out, and how many had its answer in.
    pub fn marks(&self) -> MarkCounts {
        self.marks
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
    pub fn method(&self) -> Method {
        self.switcher.method()
    }

    pub fn handle(&mut self, event: Event) -> Vec<Effect> {
        let mut fx = Vec::new();
        match event {
            Event::Start => self.start(&mut fx),
            Event::Tick(t) => self.tick(t, &mut fx),
            Event::Stick(source, raw) => self.on_stick(source, raw, &mut fx),
            Event::DPad(d) => self.dpad(d, &mut fx),
            Event::CycleGroup => self.cycle(&mut fx),
            Event::EStop => self.estop(&mut fx),
            Event::ReleaseStop => self.release_stop(&mut fx),
            Event::InputConnected(source, name) => {
                if !self.inputs.iter().any(|(s, n)| *s == source && *n == name) {
                    self.inputs.push((source, name.clone()));
                }
                self.notice(
                    NoticeKind::Safety,
                    &format!("Input connected: {name}"),
                    &mut fx,
                );
            }
            Event::InputLost(source, name) => self.input_lost(source, name, &mut fx),
            Event::Arm(state) => self.on_arm(state, &mut fx),
            Event::ArmLost(reason) => self.arm_lost(reason, &mut fx),
            Event::ArmRefused(reason) => self.arm_refused(reason, &mut fx),
            // From outside the session: files, the session log, the LLM's set-up, the
            // experimenter's keys.
            Event::Notice(message) => self.notice(NoticeKind::Experimenter, &message, &mut fx),
            Event::Predicted { id, result } => self.on_predicted(id, result, &mut fx),
            Event::RulesWritten { id, result } => self.on_rules_written(id, result, &mut fx),
            Event::ShadowPredicted { id, result } => self.on_shadow_predicted(id, result, &mut fx),
            Event::ShadowRulesWritten { id, result } => {
                self.on_shadow_rules_written(id, result, &mut fx)
            }
            Event::Experimenter(command) => self.experimenter(command, &mut fx),
            Event::Quit => {
                self.stop_for_quit(&mut fx);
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
        // The method's first prompt and the first state record describe the arm as measured,
        // never the task file's start pose standing in for it: a real arm reports its first
        // pose a moment after the link is up, and may stand anywhere.
        if self.arm.is_none() {
            if !self.start_pending {
                self.start_pending = true;
                self.notice(
                    NoticeKind::Safety,
                    "Waiting for the arm: the trial starts with its first pose reading",
                    fx,
                );
            }
            return;
        }
        self.start_pending = false;
        self.started = true;
        let mode = self.switcher.start_mode();
        self.mode = mode;
        self.committed = mode;
        fx.push(Effect::Log(LogRecord::TrialStart {
            at_ms: ms(self.now),
            task: self.setup.task.name.clone(),
            layout: self.setup.layout,
            trial: self.setup.trial,
            method: self.switcher.method(),
            mode,
        }));
        self.warn_if_far_from_start(fx);
        self.shadows_start(fx);
        self.trigger(Trigger::TaskStart, fx);
        fx.push(Effect::Redraw);
    }

    /// Tells the experimenter when the trial starts with the arm well away from the task's
    /// start pose (the objects' relations, and the first prediction, are about where it is).
    fn warn_if_far_from_start(&mut self, fx: &mut Vec<Effect>) {
        let Some(arm) = &self.arm else { return };
        let start = &self.setup.task.start;
        let (cm, deg) = (arm.pose.distance_cm(start), arm.pose.angle_to_deg(start));
        if cm > FAR_FROM_START_CM || deg > FAR_FROM_START_DEG {
            let text = format!(
                "The arm is {cm:.0} cm and {deg:.0}° from the task's start pose: move it \
                 there (homing, h, in a study) if the trial should start from it"
            );
            self.notice(NoticeKind::Experimenter, &text, fx);
        }
    }

    fn tick(&mut self, t: Time, fx: &mut Vec<Effect>) {
        let had_highlight = self.highlighted();
        let asking_shown = self.asking_shown();
        self.now = self.now.max(t);
        self.watch(fx);
        self.drive(fx, true);
        self.rest_triggers(fx);
        self.apply_due(fx);
        self.shadows_apply_due(fx);
        if had_highlight || self.highlighted() || self.asking_shown() != asking_shown {
            fx.push(Effect::Redraw);
        }
    }

    /// How long the predictor has been asking, in the tenths of a second the status line
    /// shows (`LLM asking 1.3 s`): while it waits, each new tenth is a redraw, so the clock
    /// counts up live.
    fn asking_shown(&self) -> Option<u128> {
        self.predictor
            .querying_since
            .map(|since| self.now.saturating_sub(since).as_millis() / 100)
    }

    /// Whether a direction is highlighted now (a highlight fading out needs a redraw).
    fn highlighted(&self) -> bool {
        self.highlights
            .iter()
            .flatten()
            .any(|h| self.now.saturating_sub(h.at) < HIGHLIGHT)
    }

    fn on_arm(&mut self, state: ArmState, fx: &mut Vec<Effect>) {
        if self.link != LinkStatus::Connected {
            let was_lost = matches!(self.link, LinkStatus::Lost(_));
            self.link = LinkStatus::Connected;
            if was_lost {
                // The "link lost" notice is no longer true: say so where it was said.
                self.notice(
                    NoticeKind::Safety,
                    "Arm link back: let go of the stick, then push it to move",
                    fx,
                );
            }
            fx.push(Effect::Redraw);
        }
        if state.faults.iter().any(|f| f.contains("emergency")) && !self.estop {
            // Stopped on the arm's side (its own e-stop button): latch here too.
            self.estop = true;
            self.halt(StopReason::EStop, fx);
            self.notice(NoticeKind::Safety, "The arm reports an emergency stop", fx);
        }
        let changed = self
            .arm
            .as_ref()
            .is_none_or(|a| a.pose != state.pose || a.gripper != state.gripper);
        for ev in self.scene.update(&state.pose, state.gripper) {
            self.scene_event(ev, fx);
        }
        self.arm = Some(state);
        if self.start_pending {
            self.start(fx);
        }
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
                self.notice(NoticeKind::Task, &format!("Holding the {object}"), fx);
                self.kinematic_trigger(Trigger::Grasp { object }, fx);
            }
            SceneEvent::Released { object, dropped } => {
                fx.push(Effect::Log(LogRecord::Release {
                    at_ms: ms(self.now),
                    object: object.clone(),
                    dropped,
                }));
                let what = if dropped { "Dropped" } else { "Released" };
                self.notice(NoticeKind::Task, &format!("{what} the {object}"), fx);
                self.kinematic_trigger(Trigger::Release { object, dropped }, fx);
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
            self.notice(NoticeKind::Task, "Task complete", fx);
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
                        self.notice(NoticeKind::Experimenter, "Marked by the experimenter", fx);
                        self.scene_event(e, fx);
                        self.check_success(fx);
                    }
                    None => self.notice(
                        NoticeKind::Experimenter,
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
                    self.notice(
                        NoticeKind::Method,
                        "Rules saved; the next prediction uses them",
                        fx,
                    );
                    self.save_learning(fx);
                } else {
                    self.notice(
                        NoticeKind::Method,
                        &format!("The {} method has no rules to edit", self.switcher.method()),
                        fx,
                    );
                }
            }
            Command::ResetLayout => {
                self.scene.reset();
                self.success = false;
                self.notice(
                    NoticeKind::Task,
                    "Layout reset: the objects are back in place",
                    fx,
                );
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
            self.notice(NoticeKind::Task, "Trial ended", fx);
        }
    }

    pub fn ended(&self) -> bool {
        self.ended
    }

    /// The examples the method learned from (for the rule editor).
    pub fn examples(&self) -> Vec<crate::core::learning::Example> {
        self.switcher.examples()
    }

    /// The rules the rule editor may edit, or `None`: this method has no rules to edit (the
    /// rule panel may still show lines, such as the heuristic's plan).
    pub fn editable_rules(&self) -> Option<Vec<String>> {
        self.switcher.stored_rules()
    }

    pub fn started(&self) -> bool {
        self.started
    }

    /// Tells `text` on the status line and in the log; `kind` says what it is about, and so
    /// whether the participant's view shows it.
    fn notice(&mut self, kind: NoticeKind, text: &str, fx: &mut Vec<Effect>) {
        let notice = Notice::new(kind, text);
        if let Some(shown) = notice.for_participant() {
            self.participant_message = Some(shown);
        }
        self.message = Some(notice);
        fx.push(Effect::Log(LogRecord::Notice {
            at_ms: ms(self.now),
            message: text.to_string(),
        }));
        fx.push(Effect::Redraw);
    }
}
