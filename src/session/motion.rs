//! Motion, and when it ends: the stick becomes a twist through the current mode, and every way
//! motion must stop is here — the stick let go, a stale command (the watchdog), a lost input,
//! a lost or refusing arm, the e-stop, quitting. This file is invariants 1 and 2 of
//! docs/ARCHITECTURE.md (motion needs fresh input; every way motion ends stops the arm) in one
//! reviewable place: each of these ends motion with a zero twist and Stop, through `halt`.

use super::record::{LogRecord, StopReason};
use super::view::{LinkStatus, MotionState, NoticeKind};
use super::{Effect, InputSource, Session, ms};
use crate::arm::ArmCommand;
use crate::core::twist::twist_for;
use crate::core::{Stick, Twist};
use std::time::Duration;

/// Stick records are written at most this often while moving.
const STICK_LOG_PERIOD: Duration = Duration::from_millis(100);

impl Session {
    /// A raw reading from `source`: shaped, remembered with its arrival time, and driven.
    pub(super) fn on_stick(&mut self, source: InputSource, raw: Stick, fx: &mut Vec<Effect>) {
        let shaped = self.setup.stick.shape(raw);
        self.readings[source.index()] = Some((shaped, self.now));
        // Only a real neutral reading re-arms motion after a safety stop: a source that fell
        // silent is not a stick let go.
        if self.rearm && !self.estop && self.combined().is_neutral() {
            self.rearm = false;
        }
        self.drive(fx, false);
    }

    /// The watchdog, on every tick: a source whose last reading is older than the watchdog
    /// period is forgotten, and if it was pushing, motion stops.
    pub(super) fn watch(&mut self, fx: &mut Vec<Effect>) {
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
            self.notice(
                NoticeKind::Safety,
                "No fresh stick command: the arm was stopped",
                fx,
            );
        }
    }

    pub(super) fn estop(&mut self, fx: &mut Vec<Effect>) {
        self.estop = true;
        self.drop_pending_mode(fx);
        self.halt(StopReason::EStop, fx);
        fx.push(Effect::Arm(ArmCommand::EmergencyStop));
        self.notice(
            NoticeKind::Safety,
            "EMERGENCY STOP: press Enter (or Start) to release",
            fx,
        );
    }

    /// Enter (or Start): releases the e-stop, or clears the arm's faults. Either way the stick
    /// must come back to neutral before it moves the arm again.
    pub(super) fn release_stop(&mut self, fx: &mut Vec<Effect>) {
        let faults = self.arm.as_ref().is_some_and(|a| !a.faults.is_empty());
        if faults && !self.estop {
            // Clearing the arm's faults is an explicit act of the experimenter.
            fx.push(Effect::Arm(ArmCommand::ClearFaults));
            self.rearm = true;
            self.notice(
                NoticeKind::Safety,
                "Faults cleared: let go of the stick, then push it to move",
                fx,
            );
        }
        if self.estop {
            self.estop = false;
            self.rearm = true;
            self.motion = MotionState::Idle;
            fx.push(Effect::Arm(ArmCommand::ClearFaults));
            self.notice(
                NoticeKind::Safety,
                "Stop released: let go of the stick, then push it to move",
                fx,
            );
        }
    }

    pub(super) fn input_lost(&mut self, source: InputSource, name: String, fx: &mut Vec<Effect>) {
        self.inputs.retain(|(s, n)| !(*s == source && *n == name));
        self.readings[source.index()] = None;
        if self.moving {
            self.halt(StopReason::InputLost, fx);
        }
        self.rearm = true;
        self.notice(
            NoticeKind::Safety,
            &format!("Input lost: {name}; the arm was stopped"),
            fx,
        );
    }

    pub(super) fn arm_lost(&mut self, reason: String, fx: &mut Vec<Effect>) {
        if self.moving {
            self.halt(StopReason::ArmLost, fx);
        }
        self.rearm = true;
        // A backend reports a lost link on every call while it lasts: tell once.
        let lost = LinkStatus::Lost(reason.clone());
        if self.link != lost {
            self.link = lost;
            self.notice(NoticeKind::Safety, &format!("Arm link lost: {reason}"), fx);
        }
    }

    /// The arm refused a command (it is still connected).
    pub(super) fn arm_refused(&mut self, reason: String, fx: &mut Vec<Effect>) {
        if self.moving {
            self.halt(StopReason::Refused, fx);
            self.rearm = true;
        }
        // Refused on every tick while it lasts: tell once.
        if self.last_refusal.as_deref() != Some(reason.as_str()) {
            self.notice(
                NoticeKind::Safety,
                &format!("The arm refused a command: {reason}"),
                fx,
            );
            self.last_refusal = Some(reason);
        }
    }

    /// Quitting leaves the arm still, moving or not.
    pub(super) fn stop_for_quit(&mut self, fx: &mut Vec<Effect>) {
        self.halt(StopReason::Quit, fx);
        if !fx.contains(&Effect::Arm(ArmCommand::Stop)) {
            fx.push(Effect::Arm(ArmCommand::Stop));
        }
    }

    /// The sum of all fresh sources' pushes.
    pub(super) fn combined(&self) -> Stick {
        let (x, y) = self
            .readings
            .iter()
            .flatten()
            .fold((0.0, 0.0), |(x, y), (s, _)| (x + s.x, y + s.y));
        Stick::new(x, y)
    }

    /// Turns the current stick into arm commands. On ticks a moving arm gets its command again,
    /// so the arm side always has a fresh one; on readings only starts and stops are sent.
    pub(super) fn drive(&mut self, fx: &mut Vec<Effect>, on_tick: bool) {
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
            self.shadows_leave_state(fx);
            self.commit_corrections(fx);
            self.moving = true;
            self.neutral_since = None;
            self.adjusting = false;
            self.motion = MotionState::Moving;
            self.driven = [false; 4];
        }
        for (d, _) in effective.pushed() {
            self.driven[d.index()] = true;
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
            // The shadow methods' corrections are counted on the stick as the log has it, so
            // a replay of the log (`lams shadow`) counts as the live run did.
            self.shadows_moved(effective, fx);
        }
        if on_tick || !was_moving || changed {
            self.send_twist(fx);
        }
        if !was_moving || changed {
            fx.push(Effect::Redraw);
        }
    }

    /// The twist of the current stick through the current mode, for the arm.
    pub(super) fn send_twist(&self, fx: &mut Vec<Effect>) {
        let twist = twist_for(&self.mode, self.effective, &self.setup.speeds);
        fx.push(Effect::Arm(ArmCommand::Move(twist)));
    }

    /// Ends motion: a zero twist, then Stop.
    pub(super) fn halt(&mut self, reason: StopReason, fx: &mut Vec<Effect>) {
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
            self.warm_state(fx);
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
}
