//! Motion, and when it ends: the stick becomes a twist through the current mode, and every way
//! motion must stop is here — the stick let go, a stale command (the watchdog), a lost input,
//! a lost or refusing arm, the e-stop, the dead-man let go, quitting. This file is invariants 1
//! and 2 of docs/ARCHITECTURE.md (motion needs fresh input; every way motion ends stops the arm)
//! in one reviewable place: each of these ends motion with a zero twist and Stop, through `halt`.

use super::record::{LogRecord, StopReason};
use super::view::{LinkStatus, MotionState, NoticeKind};
use super::{Effect, InputSource, Session, StopOrigin, ms};
use crate::arm::ArmCommand;
use crate::core::Time;
use crate::core::twist::twist_for;
use crate::core::{Stick, Twist};
use std::time::Duration;

/// Stick records are written at most this often while moving.
const STICK_LOG_PERIOD: Duration = Duration::from_millis(100);

/// The e-stop's latch: where it was pressed from. A stop is released only where the arm can be
/// seen: a release at the robot PC (its terminal, the gamepad) lets go of every latch; a console
/// lets go of its own latch only, so a stop pressed at the robot PC, by the arm's own button or
/// by another console holds. The study's screens between trials keep one of these too, so the
/// rule is the same on every screen.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Latch {
    held_by: Vec<StopOrigin>,
}

/// What a release asked of a [`Latch`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Release {
    /// Nothing was latched.
    NotLatched,
    /// The stop let go.
    Released,
    /// The stop holds, latched from these places (a console may release only its own).
    Held(Vec<StopOrigin>),
}

impl Latch {
    pub fn latched(&self) -> bool {
        !self.held_by.is_empty()
    }

    /// Where the stop is latched from, in the order it was pressed.
    pub fn held_by(&self) -> &[StopOrigin] {
        &self.held_by
    }

    /// A press of the stop at `from`; returns whether it was not latched before.
    pub fn latch(&mut self, from: StopOrigin) -> bool {
        let newly = self.held_by.is_empty();
        if !self.held_by.contains(&from) {
            self.held_by.push(from);
        }
        newly
    }

    /// A release asked from `from`.
    pub fn release(&mut self, from: StopOrigin) -> Release {
        if self.held_by.is_empty() {
            return Release::NotLatched;
        }
        if from.at_robot() {
            self.held_by.clear();
        } else {
            self.held_by.retain(|o| *o != from);
        }
        if self.held_by.is_empty() {
            Release::Released
        } else {
            Release::Held(self.held_by.clone())
        }
    }

    /// What the screen says of a stop that holds after a release from `from`.
    pub fn held_message(from: StopOrigin, held_by: &[StopOrigin]) -> String {
        let at_robot = held_by.iter().any(|o| o.at_robot());
        let places: Vec<String> = held_by.iter().map(ToString::to_string).collect();
        if at_robot && !from.at_robot() {
            format!(
                "The stop was pressed at the robot PC ({}): release it there, where the arm \
                 is seen (Enter or Start)",
                places.join(", ")
            )
        } else {
            format!(
                "The stop holds: pressed from {} too; release it there or at the robot PC",
                places.join(", ")
            )
        }
    }
}

/// The motion gate: what the input asks for and whether it may move the arm. It holds every
/// source's latest reading, the stick as it drives the arm, and what inhibits it (the e-stop,
/// the re-arm after a safety stop).
#[derive(Debug, Default)]
pub(super) struct Gate {
    /// The latest shaped reading of each source that sent one, with its arrival time.
    pub(super) readings: Vec<(InputSource, Stick, Time)>,
    /// The input devices connected, by source and name.
    pub(super) inputs: Vec<(InputSource, String)>,
    /// The stick as it drives the arm (neutral while motion is inhibited).
    pub(super) effective: Stick,
    pub(super) moving: bool,
    pub(super) state: MotionState,
    pub(super) latch: Latch,
    /// After a safety stop the stick must come back to neutral before it moves the arm again.
    pub(super) rearm: bool,
    /// When the stick returned to neutral after a movement, until the pause trigger fires.
    pub(super) neutral_since: Option<Time>,
    /// The directions pushed in the current movement, or in the last one while at rest: the
    /// ones an early switch leaves to the pause mark.
    pub(super) driven: [bool; 4],
    pub(super) last_stick_log: Option<Time>,
    /// The last refusal told, so a refusal repeated every tick is told once.
    pub(super) last_refusal: Option<String>,
    /// The source whose dead-man button is held, if one is.
    pub(super) deadman: Option<InputSource>,
    /// Sources connected whose first reading has not come yet.
    pub(super) connecting: Vec<InputSource>,
    /// Sources whose first reading pushed: they drive nothing until they read neutral.
    pub(super) refused: Vec<InputSource>,
}

/// What a reading did to its source's standing, when it changed it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Refusal {
    /// The first reading after the source connected pushes: a stuck or miscalibrated axis,
    /// or a switch held down. It drives nothing until it reads neutral.
    Refused,
    /// A refused source reads neutral: it may drive from now on.
    Accepted,
}

/// What the stick does to the arm, as the gate sees it on a reading or a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Drive {
    /// At rest, as it was.
    Rests,
    /// It came to rest: the movement ends.
    Stops,
    /// A movement begins, with this stick.
    Starts(Stick),
    /// The movement goes on with this stick, changed since the last reading or not.
    Goes { stick: Stick, changed: bool },
}

impl Gate {
    /// Remembers `source`'s shaped reading, arrived at `now`; a real neutral reading re-arms
    /// motion after a safety stop (a source that fell silent is not a stick let go). A source
    /// whose first reading after it connected pushes (beyond the dead zone: `shaped` is not
    /// neutral) is refused, and read as neutral, until it reads neutral; returns when that
    /// standing changes.
    pub(super) fn read(
        &mut self,
        source: InputSource,
        shaped: Stick,
        now: Time,
    ) -> Option<Refusal> {
        let mut told = None;
        if let Some(i) = self.connecting.iter().position(|s| *s == source) {
            self.connecting.remove(i);
            if !shaped.is_neutral() && !self.refused.contains(&source) {
                self.refused.push(source);
                told = Some(Refusal::Refused);
            }
        } else if self.refused.contains(&source) && shaped.is_neutral() {
            self.refused.retain(|s| *s != source);
            told = Some(Refusal::Accepted);
        }
        let shaped = if self.refused.contains(&source) {
            Stick::NEUTRAL
        } else {
            shaped
        };
        match self.readings.iter_mut().find(|(s, _, _)| *s == source) {
            Some(r) => *r = (source, shaped, now),
            None => self.readings.push((source, shaped, now)),
        }
        if self.rearm && !self.latch.latched() && self.combined().is_neutral() {
            self.rearm = false;
        }
        told
    }

    /// `source` connected: its first reading decides whether it may drive.
    pub(super) fn connect(&mut self, source: InputSource) {
        if !self.connecting.contains(&source) {
            self.connecting.push(source);
        }
    }

    /// Forgets `source`'s reading (it was lost).
    pub(super) fn forget(&mut self, source: InputSource) {
        self.readings.retain(|(s, _, _)| *s != source);
        self.connecting.retain(|s| *s != source);
        self.refused.retain(|s| *s != source);
    }

    /// Forgets every reading older than `watchdog` at `now`; returns whether one of them was
    /// pushing (a stale push is a fault; a stale neutral reading just means a quiet source).
    pub(super) fn expire(&mut self, now: Time, watchdog: Duration) -> bool {
        let mut tripped = false;
        self.readings.retain(|(_, stick, at)| {
            let stale = now.saturating_sub(*at) > watchdog;
            tripped |= stale && !stick.is_neutral();
            !stale
        });
        tripped
    }

    /// The sum of all fresh sources' pushes.
    pub(super) fn combined(&self) -> Stick {
        let (x, y) = self
            .readings
            .iter()
            .fold((0.0, 0.0), |(x, y), (_, s, _)| (x + s.x, y + s.y));
        Stick::new(x, y)
    }

    /// What the stick, as far as it may, does to the arm now.
    pub(super) fn drive(&self, started: bool) -> Drive {
        let effective = if self.inhibited(started) {
            Stick::NEUTRAL
        } else {
            self.combined()
        };
        if effective.is_neutral() {
            return if self.moving {
                Drive::Stops
            } else {
                Drive::Rests
            };
        }
        if !self.moving {
            return Drive::Starts(effective);
        }
        Drive::Goes {
            stick: effective,
            changed: effective != self.effective,
        }
    }

    /// A movement begins: whatever was refused is forgotten, and no direction is driven yet.
    pub(super) fn begin(&mut self) {
        self.last_refusal = None;
        self.moving = true;
        self.neutral_since = None;
        self.state = MotionState::Moving;
        self.driven = [false; 4];
    }

    /// Whether motion is held back: the e-stop, a re-arm pending, or a trial not started.
    pub(super) fn inhibited(&self, started: bool) -> bool {
        self.latch.latched() || self.rearm || !started
    }
}

impl Session {
    /// A raw reading from `source`: shaped, remembered with its arrival time, and driven.
    pub(super) fn on_stick(&mut self, source: InputSource, raw: Stick, fx: &mut Vec<Effect>) {
        let shaped = self.setup.settings.stick.shape(raw);
        self.input_stick(source, shaped, fx);
    }

    /// The watchdog, on every tick: a source whose last reading is older than the watchdog
    /// period is forgotten, and if it was pushing, motion stops.
    pub(super) fn watch(&mut self, fx: &mut Vec<Effect>) {
        let tripped = self
            .gate
            .expire(self.now, self.setup.settings.control.watchdog());
        if tripped && self.gate.moving {
            self.halt(StopReason::Watchdog, fx);
            self.gate.rearm = true;
            self.notice(
                NoticeKind::Safety,
                "No fresh stick command: the arm was stopped",
                fx,
            );
        }
    }

    /// The e-stop pressed at `from`: latched (pressed again while latched, it is sent to the arm
    /// again and only logged), and logged with where it came from.
    pub(super) fn estop(&mut self, from: StopOrigin, fx: &mut Vec<Effect>) {
        let newly = self.gate.latch.latch(from);
        fx.push(Effect::Log(LogRecord::EStop {
            at_ms: ms(self.now),
            from,
        }));
        if newly {
            self.drop_pending_mode(fx);
            self.halt(StopReason::EStop, fx);
        }
        fx.push(Effect::Arm(ArmCommand::EmergencyStop));
        if newly {
            let release = if from.at_robot() {
                "press Enter (or Start) to release".to_string()
            } else {
                format!("pressed at {from}; Enter there (or at the robot PC) releases")
            };
            self.notice(
                NoticeKind::Safety,
                &format!("EMERGENCY STOP: {release}"),
                fx,
            );
        }
    }

    /// Enter (or Start) at `from`: releases the e-stop where the rule lets it (see [`Latch`]),
    /// or clears the arm's faults. Either way the stick must come back to neutral before it
    /// moves the arm again.
    pub(super) fn release_stop(&mut self, from: StopOrigin, fx: &mut Vec<Effect>) {
        let faults = self
            .arm
            .state
            .as_ref()
            .is_some_and(|a| !a.faults.is_empty());
        let release = self.gate.latch.release(from);
        if release != Release::NotLatched {
            let held_by = match &release {
                Release::Held(held_by) => held_by.clone(),
                _ => Vec::new(),
            };
            fx.push(Effect::Log(LogRecord::StopRelease {
                at_ms: ms(self.now),
                from,
                released: release == Release::Released,
                held_by,
            }));
        }
        match release {
            Release::NotLatched if faults => {
                // Clearing the arm's faults is an explicit act of the experimenter.
                fx.push(Effect::Arm(ArmCommand::ClearFaults));
                self.gate.rearm = true;
                self.notice(
                    NoticeKind::Safety,
                    "Faults cleared: let go of the stick, then push it to move",
                    fx,
                );
            }
            Release::NotLatched => {}
            Release::Released => {
                self.gate.rearm = true;
                self.gate.state = MotionState::Idle;
                fx.push(Effect::Arm(ArmCommand::ClearFaults));
                self.notice(
                    NoticeKind::Safety,
                    "Stop released: let go of the stick, then push it to move",
                    fx,
                );
            }
            Release::Held(held_by) => {
                self.notice(NoticeKind::Safety, &Latch::held_message(from, &held_by), fx);
            }
        }
    }

    /// The dead-man button of `source`, held or let go: the arm's safety layer is told. Let go
    /// while the dead-man is required, the safety layer stops the arm there at once and refuses
    /// the next twist, which ends the motion here as a refusal (zero twist, Stop, re-arm).
    pub(super) fn deadman(&mut self, source: InputSource, held: bool, fx: &mut Vec<Effect>) {
        if held {
            self.gate.deadman = Some(source);
        } else if self.gate.deadman == Some(source) {
            self.gate.deadman = None;
        }
        fx.push(Effect::Deadman(held));
    }

    pub(super) fn input_lost(&mut self, source: InputSource, name: String, fx: &mut Vec<Effect>) {
        self.gate
            .inputs
            .retain(|(s, n)| !(*s == source && *n == name));
        self.gate.forget(source);
        self.inputs.forget(source);
        if self.gate.deadman == Some(source) {
            // A lost device holds no button.
            self.deadman(source, false, fx);
        }
        if self.gate.moving {
            self.halt(StopReason::InputLost, fx);
        }
        self.gate.rearm = true;
        self.notice(
            NoticeKind::Safety,
            &format!("Input lost: {name}; the arm was stopped"),
            fx,
        );
    }

    pub(super) fn arm_lost(&mut self, reason: String, fx: &mut Vec<Effect>) {
        if self.gate.moving {
            self.halt(StopReason::ArmLost, fx);
        }
        self.gate.rearm = true;
        // A backend reports a lost link on every call while it lasts: tell once.
        let lost = LinkStatus::Lost(reason.clone());
        if self.arm.link != lost {
            self.arm.link = lost;
            self.notice(NoticeKind::Safety, &format!("Arm link lost: {reason}"), fx);
        }
    }

    /// The arm refused a command (it is still connected).
    pub(super) fn arm_refused(&mut self, reason: String, fx: &mut Vec<Effect>) {
        if self.gate.moving {
            self.halt(StopReason::Refused, fx);
            self.gate.rearm = true;
        }
        // Refused on every tick while it lasts: tell once.
        if self.gate.last_refusal.as_deref() != Some(reason.as_str()) {
            self.notice(
                NoticeKind::Safety,
                &format!("The arm refused a command: {reason}"),
                fx,
            );
            self.gate.last_refusal = Some(reason);
        }
    }

    /// Quitting leaves the arm still, moving or not.
    pub(super) fn stop_for_quit(&mut self, fx: &mut Vec<Effect>) {
        self.halt(StopReason::Quit, fx);
        if !fx.contains(&Effect::Arm(ArmCommand::Stop)) {
            fx.push(Effect::Arm(ArmCommand::Stop));
        }
    }

    /// The stick has moved on while the arm moves: the directions it pushes are driven (and
    /// what the mode has there is what the user executed), and a stick record is written at
    /// most every [`STICK_LOG_PERIOD`]. Returns whether it was.
    pub(super) fn record_push(&mut self, effective: Stick, fx: &mut Vec<Effect>) -> bool {
        for (d, _) in effective.pushed() {
            self.gate.driven[d.index()] = true;
            if let Some(a) = self.book.mode.get(d) {
                self.book.last_executed[d.index()] = Some(a);
            }
        }
        self.gate.effective = effective;
        let due = self
            .gate
            .last_stick_log
            .is_none_or(|t| self.now.saturating_sub(t) >= STICK_LOG_PERIOD);
        if !due {
            return false;
        }
        self.gate.last_stick_log = Some(self.now);
        let input_age_ms = self
            .gate
            .readings
            .iter()
            .filter(|(_, stick, _)| !stick.is_neutral())
            .map(|(_, _, at)| ms(self.now.saturating_sub(*at)))
            .max();
        fx.push(Effect::Log(LogRecord::Stick {
            at_ms: ms(self.now),
            x: effective.x,
            y: effective.y,
            input_age_ms,
        }));
        true
    }

    /// The twist of the current stick through the current mode, for the arm.
    pub(super) fn send_twist(&self, fx: &mut Vec<Effect>) {
        let twist = twist_for(
            &self.book.mode,
            self.gate.effective,
            &self.setup.settings.speeds,
        );
        fx.push(Effect::Arm(ArmCommand::Move(twist)));
    }

    /// Ends motion: a zero twist, then Stop.
    pub(super) fn halt(&mut self, reason: StopReason, fx: &mut Vec<Effect>) {
        let was_moving = self.gate.moving;
        self.gate.moving = false;
        self.gate.effective = Stick::NEUTRAL;
        if was_moving || reason != StopReason::Neutral {
            fx.push(Effect::Arm(ArmCommand::Move(Twist::ZERO)));
            fx.push(Effect::Arm(ArmCommand::Stop));
            fx.push(Effect::Log(LogRecord::Stop {
                at_ms: ms(self.now),
                reason,
            }));
        }
        if was_moving && reason == StopReason::Neutral {
            self.gate.neutral_since = Some(self.now);
        }
        self.gate.state = match reason {
            StopReason::Neutral
            | StopReason::Quit
            | StopReason::ArmLost
            | StopReason::Refused
            | StopReason::SwitchHeld => MotionState::Idle,
            StopReason::Watchdog => MotionState::Watchdog,
            StopReason::InputLost => MotionState::InputLost,
            StopReason::EStop => MotionState::EStop,
        };
        fx.push(Effect::Redraw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
    }

    #[test]
    fn the_gate_sums_fresh_sources_and_forgets_stale_ones() {
        let mut g = Gate::default();
        g.read(InputSource::Keyboard, Stick::new(0.5, 0.0), ms(0));
        g.read(InputSource::Gamepad, Stick::new(0.25, 1.0), ms(50));
        assert_eq!(g.combined(), Stick::new(0.75, 1.0));
        // A newer reading from the same source replaces its last one.
        g.read(InputSource::Keyboard, Stick::NEUTRAL, ms(60));
        assert_eq!(g.combined(), Stick::new(0.25, 1.0));
        // At 200 ms with a 100 ms watchdog the gamepad's push (at 50) is stale: a fault.
        assert!(g.expire(ms(151), ms(100)));
        assert_eq!(
            g.readings.len(),
            1,
            "the keyboard's neutral (at 60) is still fresh"
        );
        // A stale neutral reading is no fault.
        assert!(!g.expire(ms(300), ms(100)));
        assert!(g.readings.is_empty());
        // Any number of sources, each once.
        for s in [
            InputSource::Script,
            InputSource::Keyboard,
            InputSource::Script,
        ] {
            g.read(s, Stick::new(0.1, 0.0), ms(300));
        }
        assert_eq!(g.readings.len(), 2);
    }

    #[test]
    fn only_a_real_neutral_reading_re_arms_and_never_under_the_e_stop() {
        let mut g = Gate {
            rearm: true,
            ..Gate::default()
        };
        g.read(InputSource::Gamepad, Stick::new(0.0, 1.0), ms(0));
        assert!(g.inhibited(true), "still pushed");
        g.forget(InputSource::Gamepad);
        assert!(g.inhibited(true), "a silent source is not a stick let go");
        g.latch.latch(StopOrigin::Terminal);
        g.read(InputSource::Gamepad, Stick::NEUTRAL, ms(10));
        assert!(g.rearm, "the e-stop holds it");
        g.latch.release(StopOrigin::Terminal);
        g.read(InputSource::Gamepad, Stick::NEUTRAL, ms(20));
        assert!(!g.inhibited(true));
        assert!(g.inhibited(false), "no motion before the trial starts");
    }

    #[test]
    fn a_source_whose_first_reading_pushes_is_read_as_neutral_until_it_reads_neutral() {
        let mut g = Gate::default();
        let up = Stick::new(0.0, 1.0);
        // Not announced (a script): its readings count at once.
        assert_eq!(g.read(InputSource::Script, up, ms(0)), None);
        assert_eq!(g.combined(), up);
        g.forget(InputSource::Script);
        g.connect(InputSource::Device(1));
        assert_eq!(
            g.read(InputSource::Device(1), up, ms(10)),
            Some(Refusal::Refused)
        );
        assert!(g.combined().is_neutral(), "refused: it drives nothing");
        assert_eq!(
            g.read(InputSource::Device(1), up, ms(20)),
            None,
            "told once"
        );
        assert!(g.combined().is_neutral());
        assert_eq!(
            g.read(InputSource::Device(1), Stick::NEUTRAL, ms(30)),
            Some(Refusal::Accepted)
        );
        assert_eq!(g.read(InputSource::Device(1), up, ms(40)), None);
        assert_eq!(g.combined(), up, "accepted: it drives");
        // Connected at rest: accepted at once; lost and connected again: asked again.
        g.connect(InputSource::Gamepad);
        assert_eq!(g.read(InputSource::Gamepad, Stick::NEUTRAL, ms(50)), None);
        g.forget(InputSource::Device(1));
        g.connect(InputSource::Device(1));
        assert_eq!(
            g.read(InputSource::Device(1), up, ms(60)),
            Some(Refusal::Refused)
        );
    }

    #[test]
    fn the_gate_says_when_a_movement_starts_goes_on_and_stops() {
        let mut g = Gate::default();
        let up = Stick::new(0.0, 1.0);
        assert_eq!(g.drive(true), Drive::Rests);
        g.read(InputSource::Gamepad, up, ms(0));
        assert_eq!(g.drive(false), Drive::Rests, "not before the trial starts");
        assert_eq!(g.drive(true), Drive::Starts(up));
        g.begin();
        g.effective = up;
        assert_eq!(
            g.drive(true),
            Drive::Goes {
                stick: up,
                changed: false
            }
        );
        let half = Stick::new(0.0, 0.5);
        g.read(InputSource::Gamepad, half, ms(20));
        assert_eq!(
            g.drive(true),
            Drive::Goes {
                stick: half,
                changed: true
            }
        );
        g.latch.latch(StopOrigin::Terminal);
        assert_eq!(
            g.drive(true),
            Drive::Stops,
            "the e-stop holds the stick neutral"
        );
    }
}
