//! The whole teleoperation logic as one deterministic state machine: events in, effects out,
//! no I/O, no async, time only from the events. The runtime, `bench` and the tests all drive
//! it the same way.
//!
//! This file has the session's state, the dispatch of events (`handle`) and the accessors; the
//! rest is spread by concern: `motion` (stick to twist and every way motion ends), `scanning`
//! (switches and one-axis devices: what a source's reading is made of), `switching`
//! (the D-pad, X and the manual-switch count), `asking` (triggers, LLM requests and answers,
//! learning), `shadow` (other methods run beside the live one, and how their corrections are
//! counted), `objects` (live object poses from a tracker, and their age), `view` (the view
//! model). `event` and `record` are the types in and out.

/// The method's view of the session, borrowing fields one by one so the method itself can be
/// borrowed mutably beside it. (Defined before the modules below, which use it.)
macro_rules! context {
    ($s:ident) => {
        $crate::session::methods::Context {
            now: $s.now,
            task: &$s.setup.task,
            scene: &$s.scene,
            arm: $s.arm.state.as_ref(),
            mode: &$s.book.mode,
            last_executed: &$s.book.last_executed,
        }
    };
}

mod asking;
pub mod event;
pub mod methods;
mod motion;
pub mod objects;
pub mod perform;
pub mod record;
pub mod scanning;
pub mod settings;
pub mod shadow;
mod switching;
pub mod view;

pub use event::{
    Answer, Command, Effect, Event, InputSource, Lane, LlmFailure, LlmFailureKind, RequestId,
    StopOrigin, Switch,
};
pub use methods::{Context, Correction, Decision, Method, ModeSwitcher, Trigger};
pub use motion::{Latch, Release};
pub use perform::Ports;
pub use record::{EndReason, LogRecord, RequestKind, StateObject, StopReason};
pub use settings::{Control, Settings, Setup};
pub use view::HIGHLIGHT;

use crate::arm::ArmState;
use crate::core::scene::{GraspBy, GripperReading, Miss, Scene, SceneEvent};
use crate::core::task::{Task, TaskError};
use crate::core::{Mode, Time};
pub use asking::{MARK_TOLERANCE, MarkCounts};
use std::time::Duration;
use view::{LinkStatus, MotionState, Notice, NoticeKind};

/// A trial starting with the arm further than this from the task's start pose (position, cm;
/// orientation, degrees) is worth a word to the experimenter: the study's layouts are measured
/// from that pose.
const FAR_FROM_START_CM: f64 = 5.0;
const FAR_FROM_START_DEG: f64 = 20.0;

/// Where the trial is in its life: every state the session can be in, so that no combination
/// of flags can say two things at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Not started: the arm does not move and the method is not asked.
    Ready,
    /// Start was asked for before the arm's first reading: it happens with that reading.
    WaitingForArm,
    /// The trial runs.
    Running,
    /// The trial's end is written; nothing more is (the arm still stops, and quitting quits).
    Ended,
}

impl Phase {
    /// Whether the trial has started (it may have ended since).
    pub fn started(self) -> bool {
        matches!(self, Phase::Running | Phase::Ended)
    }
}

/// The arm as the session knows it: its last reading and its link.
struct ArmSide {
    state: Option<ArmState>,
    link: LinkStatus,
}

/// What the status line says: the last notice, and the last one the participant may read, as
/// they read it.
#[derive(Default)]
struct Notices {
    message: Option<Notice>,
    participant: Option<Notice>,
}

/// The session: its setup, scene and method, the clock, the phase, and the parts that each keep
/// their own state — the motion gate (`motion`), the mode book (`switching`), the asker
/// (`asking`), the shadows (`shadow`) — wired together by [`Session::handle`].
pub struct Session {
    setup: Setup,
    scene: Scene,
    switcher: Box<dyn ModeSwitcher>,
    now: Time,
    phase: Phase,
    gate: motion::Gate,
    inputs: scanning::Inputs,
    book: switching::ModeBook,
    asker: asking::Asker,
    shadows: shadow::Shadows,
    arm: ArmSide,
    notices: Notices,
    success: bool,
    live: objects::LiveObjects,
}

fn ms(t: Time) -> u64 {
    t.as_millis() as u64
}

impl Session {
    pub fn new(setup: Setup, switcher: Box<dyn ModeSwitcher>) -> Result<Session, TaskError> {
        let scene = setup
            .task
            .scene(setup.layout)?
            .with_decision(setup.settings.gripper.decision());
        let mode = switcher.start_mode();
        Ok(Session {
            setup,
            scene,
            switcher,
            now: Duration::ZERO,
            phase: Phase::Ready,
            gate: motion::Gate::default(),
            inputs: scanning::Inputs::default(),
            book: switching::ModeBook::new(mode),
            asker: asking::Asker::default(),
            shadows: shadow::Shadows::default(),
            arm: ArmSide {
                state: None,
                link: LinkStatus::Connecting,
            },
            notices: Notices::default(),
            success: false,
            live: objects::LiveObjects::default(),
        })
    }

    pub fn mode(&self) -> Mode {
        self.book.mode
    }
    pub fn switches(&self) -> u32 {
        self.book.switches
    }
    /// The pause marks reached with a prediction out, and how many had its answer in.
    pub fn marks(&self) -> MarkCounts {
        self.asker.marks
    }
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
    pub fn now(&self) -> Time {
        self.now
    }
    pub fn motion(&self) -> MotionState {
        self.gate.state
    }
    pub fn is_moving(&self) -> bool {
        self.gate.moving
    }
    pub fn success(&self) -> bool {
        self.success
    }
    pub fn task(&self) -> &Task {
        &self.setup.task
    }
    pub fn arm_state(&self) -> Option<&ArmState> {
        self.arm.state.as_ref()
    }
    pub fn method(&self) -> Method {
        self.switcher.method()
    }
    /// Motion is held back until the stick reads neutral: after a safety stop (the watchdog, a
    /// lost input or arm, a released stop), or while the e-stop holds.
    pub fn held_back(&self) -> bool {
        self.gate.latch.latched() || self.gate.rearm
    }
    /// The trial's number in the study, if it has one.
    pub fn trial(&self) -> Option<u32> {
        self.setup.trial
    }

    pub fn handle(&mut self, event: Event) -> Vec<Effect> {
        let mut fx = Vec::new();
        match event {
            Event::Start => self.start(&mut fx),
            Event::Tick(t) => self.tick(t, &mut fx),
            Event::Stick(source, raw) => self.on_stick(source, raw, &mut fx),
            Event::Axis(source, v) => self.on_axis(source, v, &mut fx),
            Event::Switch {
                source,
                switch,
                pressed,
            } => self.on_switch(source, switch, pressed, &mut fx),
            Event::DPad(d) => self.dpad(d, &mut fx),
            Event::CycleGroup => self.cycle(&mut fx),
            Event::EStop(from) => self.estop(from, &mut fx),
            Event::ReleaseStop(from) => self.release_stop(from, &mut fx),
            Event::InputConnected(source, name) => {
                if !self
                    .gate
                    .inputs
                    .iter()
                    .any(|(s, n)| *s == source && *n == name)
                {
                    self.gate.inputs.push((source, name.clone()));
                }
                self.gate.connect(source);
                self.notice(
                    NoticeKind::Safety,
                    &format!("Input connected: {name}"),
                    &mut fx,
                );
            }
            Event::InputLost(source, name) => self.input_lost(source, name, &mut fx),
            Event::Deadman(source, held) => self.deadman(source, held, &mut fx),
            Event::Arm(state) => self.on_arm(state, &mut fx),
            Event::ObjectPose {
                name,
                pose,
                at,
                source,
                max_age,
            } => self.on_object_pose(name, pose, at, source, max_age, &mut fx),
            Event::ArmLost(reason) => self.arm_lost(reason, &mut fx),
            Event::ArmRefused(reason) => self.arm_refused(reason, &mut fx),
            // From outside the session: files, the session log, the LLM's set-up, the
            // experimenter's keys.
            Event::Notice(message) => self.notice(NoticeKind::Experimenter, &message, &mut fx),
            Event::Answered { lane, id, answer } => match (lane, answer) {
                (Lane::Live, Answer::Mode(result)) => self.on_predicted(id, result, &mut fx),
                (Lane::Live, Answer::Rules(result)) => self.on_rules_written(id, result, &mut fx),
                (Lane::Shadow(m), Answer::Mode(result)) => {
                    self.on_shadow_predicted(m, id, result, &mut fx)
                }
                (Lane::Shadow(m), Answer::Rules(result)) => {
                    self.on_shadow_rules_written(m, id, result, &mut fx)
                }
            },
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
        if self.phase.started() {
            return;
        }
        // The method's first prompt and the first state record describe the arm as measured,
        // never the task file's start pose standing in for it: a real arm reports its first
        // pose a moment after the link is up, and may stand anywhere.
        if self.arm.state.is_none() {
            if self.phase != Phase::WaitingForArm {
                self.phase = Phase::WaitingForArm;
                self.notice(
                    NoticeKind::Safety,
                    "Waiting for the arm: the trial starts with its first pose reading",
                    fx,
                );
            }
            return;
        }
        self.phase = Phase::Running;
        // A scan starts from the first direction of its order as the trial starts.
        self.inputs.scan_at = 0;
        self.inputs.scan_since = self.now;
        let mode = self.switcher.start_mode();
        self.book.mode = mode;
        self.book.committed = mode;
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
        let Some(arm) = &self.arm.state else { return };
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
        self.refresh_sightings(fx);
        self.scan_tick(fx);
        self.watch(fx);
        self.drive(fx, true);
        self.rest_triggers(fx);
        self.apply_due(fx);
        self.shadows_apply_due(fx);
        if had_highlight || self.highlighted() || self.asking_shown() != asking_shown {
            fx.push(Effect::Redraw);
        }
    }

    /// The stick drives the arm as far as the gate lets it, and what follows in the other parts,
    /// in order: a movement that begins leaves the state a request was about (the live and the
    /// shadow methods') and commits the corrections made at rest; each stick record is what the
    /// shadow methods count their corrections on (so a replay of the log counts as the live run
    /// did); a movement that ends warms the prompt of the state it ends in. On ticks a moving
    /// arm gets its command again, so the arm side always has a fresh one; on readings only
    /// starts, changes and stops are sent.
    fn drive(&mut self, fx: &mut Vec<Effect>, on_tick: bool) {
        let (stick, starting, changed) = match self.gate.drive(self.phase.started()) {
            motion::Drive::Rests => return,
            motion::Drive::Stops => {
                self.halt(StopReason::Neutral, fx);
                self.warm_state(fx);
                return;
            }
            motion::Drive::Starts(stick) => {
                self.drop_pending_mode(fx);
                self.shadows_leave_state(fx);
                self.commit_corrections(fx);
                self.gate.begin();
                self.book.adjusting = false;
                (stick, true, true)
            }
            motion::Drive::Goes { stick, changed } => (stick, false, changed),
        };
        if self.record_push(stick, fx) {
            self.shadows_moved(stick, fx);
        }
        if on_tick || starting || changed {
            self.send_twist(fx);
        }
        if starting || changed {
            fx.push(Effect::Redraw);
        }
    }

    /// How long the predictor has been asking, in the tenths of a second the status line
    /// shows (`LLM asking 1.3 s`): while it waits, each new tenth is a redraw, so the clock
    /// counts up live.
    fn asking_shown(&self) -> Option<u128> {
        self.asker
            .predictor
            .querying_since
            .map(|since| self.now.saturating_sub(since).as_millis() / 100)
    }

    /// Whether a direction is highlighted now (a highlight fading out needs a redraw).
    fn highlighted(&self) -> bool {
        self.book
            .highlights
            .iter()
            .flatten()
            .any(|h| self.now.saturating_sub(h.at) < HIGHLIGHT)
    }

    fn on_arm(&mut self, state: ArmState, fx: &mut Vec<Effect>) {
        if self.arm.link != LinkStatus::Connected {
            let was_lost = matches!(self.arm.link, LinkStatus::Lost(_));
            self.arm.link = LinkStatus::Connected;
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
        if state.faults.iter().any(|f| f.contains("emergency")) && !self.gate.latch.latched() {
            // Stopped on the arm's side (its own e-stop button): latch here too, released at
            // the robot PC.
            self.gate.latch.latch(StopOrigin::Arm);
            fx.push(Effect::Log(LogRecord::EStop {
                at_ms: ms(self.now),
                from: StopOrigin::Arm,
            }));
            self.halt(StopReason::EStop, fx);
            self.notice(NoticeKind::Safety, "The arm reports an emergency stop", fx);
        }
        let changed = self
            .arm
            .state
            .as_ref()
            .is_none_or(|a| a.pose != state.pose || a.gripper != state.gripper);
        let reading = GripperReading {
            time: self.now,
            position: state.gripper,
            // lams' gripper speed closes when negative.
            closing: state.twist.gripper < 0.0,
        };
        for ev in self.scene.follow(&state.pose, reading) {
            self.scene_event(ev, fx);
        }
        self.arm.state = Some(state);
        if self.phase == Phase::WaitingForArm {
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
            SceneEvent::Grasped {
                object,
                by,
                gripper,
            } => {
                fx.push(Effect::Log(LogRecord::Grasp {
                    at_ms: ms(self.now),
                    object: object.clone(),
                    by: Some(by),
                    gripper,
                }));
                let felt = match (by, gripper) {
                    (GraspBy::Feedback, Some(g)) => {
                        format!(" (the gripper stopped at {:.0} %)", g * 100.0)
                    }
                    _ => String::new(),
                };
                self.notice(NoticeKind::Task, &format!("Holding the {object}{felt}"), fx);
                self.kinematic_trigger(Trigger::Grasp { object }, fx);
            }
            SceneEvent::NothingGrasped { gripper, why } => {
                fx.push(Effect::Log(LogRecord::NothingGrasped {
                    at_ms: ms(self.now),
                    gripper,
                    why,
                }));
                let text = match why {
                    Miss::ClosedFully => "The gripper closed fully: nothing grasped".to_string(),
                    Miss::NothingInReach => format!(
                        "The gripper stopped at {:.0} % but no object is in reach: nothing \
                         grasped (g marks a grasp)",
                        gripper * 100.0
                    ),
                };
                self.notice(NoticeKind::Task, &text, fx);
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
                switches: self.book.switches,
            }));
            self.notice(NoticeKind::Task, "Task complete", fx);
        }
        self.success = success;
    }

    fn experimenter(&mut self, command: Command, fx: &mut Vec<Effect>) {
        match command {
            Command::EndTrial => {
                if self.gate.moving {
                    self.halt(StopReason::Quit, fx);
                }
                self.end_trial(EndReason::Experimenter, fx)
            }
            Command::MarkGrasp | Command::MarkRelease => {
                let pose = self
                    .arm
                    .state
                    .as_ref()
                    .map_or(self.setup.task.start, |a| a.pose);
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
        if self.phase != Phase::Running {
            return;
        }
        self.phase = Phase::Ended;
        fx.push(Effect::Log(LogRecord::TrialEnd {
            at_ms: ms(self.now),
            switches: self.book.switches,
            success: self.success,
            reason,
        }));
        if reason == EndReason::Experimenter {
            self.notice(NoticeKind::Task, "Trial ended", fx);
        }
    }

    pub fn ended(&self) -> bool {
        self.phase == Phase::Ended
    }

    pub fn phase(&self) -> Phase {
        self.phase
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
        self.phase.started()
    }

    /// Tells `text` on the status line and in the log; `kind` says what it is about, and so
    /// whether the participant's view shows it.
    fn notice(&mut self, kind: NoticeKind, text: &str, fx: &mut Vec<Effect>) {
        let notice = Notice::new(kind, text);
        if let Some(shown) = notice.for_participant() {
            self.notices.participant = Some(shown);
        }
        self.notices.message = Some(notice);
        fx.push(Effect::Log(LogRecord::Notice {
            at_ms: ms(self.now),
            message: text.to_string(),
        }));
        fx.push(Effect::Redraw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::methods::{MethodSetup, method};

    fn session() -> Session {
        let task = Task::load("water-pouring", None).unwrap();
        let setup = Setup::new(task, 0, Settings::default());
        Session::new(
            setup,
            method(Method::Manual, &MethodSetup::default()).unwrap(),
        )
        .unwrap()
    }

    fn arm_at_start(s: &Session) -> Event {
        Event::Arm(ArmState {
            time: Duration::ZERO,
            pose: s.task().start,
            gripper: 0.0,
            twist: crate::core::Twist::ZERO,
            faults: vec![],
        })
    }

    #[test]
    fn the_phase_goes_ready_waiting_running_ended_and_never_back() {
        let mut s = session();
        assert_eq!(s.phase(), Phase::Ready);
        // Ending a trial that has not started writes nothing.
        s.handle(Event::Experimenter(Command::EndTrial));
        assert_eq!(s.phase(), Phase::Ready);
        s.handle(Event::Start);
        assert_eq!(s.phase(), Phase::WaitingForArm, "no reading yet");
        let arm = arm_at_start(&s);
        s.handle(arm.clone());
        assert_eq!(s.phase(), Phase::Running, "started with the first reading");
        assert!(
            s.handle(Event::Start).is_empty(),
            "a second start is nothing"
        );
        s.handle(Event::Experimenter(Command::EndTrial));
        assert_eq!(s.phase(), Phase::Ended);
        let fx = s.handle(Event::Quit);
        let ends = fx
            .iter()
            .filter(|e| matches!(e, Effect::Log(LogRecord::TrialEnd { .. })))
            .count();
        assert_eq!(ends, 0, "the end is written once");
        assert!(fx.contains(&Effect::Quit));
        s.handle(Event::Start);
        assert_eq!(s.phase(), Phase::Ended);
    }
}
