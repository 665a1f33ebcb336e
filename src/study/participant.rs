//! A simulated participant: follows the task's plan of sub-goals the way a careful person
//! would — one motion at a time, the one that most reduces what is left (positions in 5 cm
//! units, angles in 15° units), finishing a motion before starting another — and switches
//! modes as the method needs: with an automatic method it pauses for the prediction first and
//! corrects with the D-pad only if the mode is still wrong; with Grouped Mapping it presses X.

use crate::core::action::PitchConvention;
use crate::core::grounding::{Axis, offsets};
use crate::core::task::PlanStep;
use crate::core::{Action, Direction, Mode, Pose, Stick, Time};
use crate::session::{Method, Session};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// How the participant behaves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticipantConfig {
    /// Time to react after a step is done or the mode changed, ms.
    pub reaction_ms: u64,
    /// How long to wait at rest for an automatic method's switch before correcting by hand, ms
    /// (the method asks after 1.5 s of rest).
    pub patience_ms: u64,
    /// Time between two button presses, ms (above the D-pad's debounce).
    pub press_gap_ms: u64,
    /// Random variation of the stick deflection, 0 (none) to 1.
    pub noise: f64,
    pub seed: u64,
    /// The stick's deadzone (as configured), so that pushes clear it.
    pub deadzone: f64,
    /// Which rotation "Pitch up" names (as configured), so the participant picks the action
    /// that turns the way they want.
    #[serde(skip)]
    pub pitch: PitchConvention,
}

impl Default for ParticipantConfig {
    fn default() -> Self {
        ParticipantConfig {
            reaction_ms: 300,
            patience_ms: 1800,
            press_gap_ms: 600,
            noise: 0.0,
            seed: 1,
            deadzone: 0.1,
            pitch: PitchConvention::default(),
        }
    }
}

/// What the participant does in one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Act {
    Stick(Stick),
    DPad(Direction),
    CycleGroup,
    /// The plan is done.
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Goal {
    Pose(Pose),
    Gripper { close: bool },
}

/// Within this the pose is reached: cm and degrees.
const DONE_CM: f64 = 0.5;
const DONE_DEG: f64 = 1.5;

pub struct Participant {
    plan: Vec<PlanStep>,
    step: usize,
    goal: Option<Goal>,
    cfg: ParticipantConfig,
    automatic: bool,
    grouped: bool,
    /// The axis being worked on (hysteresis), `Axis::ALL` index.
    axis: Option<usize>,
    wanted: Option<Action>,
    waiting_since: Option<Time>,
    last_press: Option<Time>,
    resume_at: Time,
    last_mode: Option<Mode>,
    rng: u64,
}

impl Participant {
    /// `method` decides how modes get switched: Manual with the D-pad, Grouped with X, any
    /// other automatically (pause, then correct).
    pub fn new(plan: Vec<PlanStep>, method: Method, cfg: ParticipantConfig) -> Participant {
        Participant {
            plan,
            step: 0,
            goal: None,
            cfg,
            automatic: !matches!(method, Method::Manual | Method::Grouped),
            grouped: method == Method::Grouped,
            axis: None,
            wanted: None,
            waiting_since: None,
            last_press: None,
            resume_at: Duration::ZERO,
            last_mode: None,
            rng: cfg.seed ^ 0x5851_f42d_4c95_7f2d,
        }
    }

    /// The action the participant needs right now (an oracle LLM answers with it).
    pub fn wanted(&self) -> Option<Action> {
        self.wanted
    }

    pub fn done(&self) -> bool {
        self.step >= self.plan.len()
    }

    fn random(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    fn goal_for(step: &PlanStep, session: &Session, ee: &Pose) -> Goal {
        match step {
            PlanStep::Reach {
                object,
                offset_cm,
                keep_orientation,
            } => {
                let target = session.scene().object(object).map_or(*ee, |o| o.pose);
                let p = target.position() + Vector3::from(*offset_cm) / 100.0;
                let r = if *keep_orientation {
                    *ee.rotation()
                } else {
                    *target.rotation()
                };
                Goal::Pose(Pose(Isometry3::from_parts(Translation3::from(p), r)))
            }
            PlanStep::Move { by_cm } => {
                let p = ee.position() + Vector3::from(*by_cm) / 100.0;
                Goal::Pose(Pose(Isometry3::from_parts(
                    Translation3::from(p),
                    *ee.rotation(),
                )))
            }
            PlanStep::Turn {
                pitch_deg,
                yaw_deg,
                roll_deg,
            } => {
                // Pitch up and roll left are negative turns about tool x and z.
                let v = Vector3::new(-pitch_deg, *yaw_deg, -roll_deg).map(f64::to_radians);
                let r = ee.rotation() * UnitQuaternion::from_scaled_axis(v);
                Goal::Pose(Pose(Isometry3::from_parts(ee.0.translation, r)))
            }
            PlanStep::Close => Goal::Gripper { close: true },
            PlanStep::Open => Goal::Gripper { close: false },
        }
    }

    /// The action that gets on with the goal, and how hard to push (0 to 1), or `None` when
    /// the goal is reached.
    fn next_action(&mut self, goal: &Goal, ee: &Pose, gripper: f64) -> Option<(Action, f64)> {
        match goal {
            Goal::Gripper { close: true } => {
                (gripper < 0.97).then_some((Action::CloseGripper, 1.0))
            }
            Goal::Gripper { close: false } => {
                (gripper > 0.03).then_some((Action::OpenGripper, 1.0))
            }
            Goal::Pose(target) => {
                let e = offsets(ee, target, self.cfg.pitch);
                let left = |i: usize| {
                    let (done, unit) = if i < 3 {
                        (DONE_CM, 5.0)
                    } else {
                        (DONE_DEG, 15.0)
                    };
                    if e[i].abs() <= done {
                        0.0
                    } else {
                        e[i].abs() / unit
                    }
                };
                let axis = match self.axis {
                    // Finish the motion in hand before starting another.
                    Some(i) if left(i) > 0.0 => i,
                    _ => (0..6)
                        .filter(|i| left(*i) > 0.0)
                        .max_by(|a, b| left(*a).total_cmp(&left(*b)))?,
                };
                self.axis = Some(axis);
                let (pos, neg) = Axis::ALL[axis].actions();
                let action = if e[axis] > 0.0 { pos } else { neg };
                // Slow down near the target, as people do.
                let near = if axis < 3 {
                    e[axis].abs() / 3.0
                } else {
                    e[axis].abs() / 8.0
                };
                Some((action, near.clamp(0.15, 1.0)))
            }
        }
    }

    fn stick(&mut self, d: Direction, magnitude: f64) -> Stick {
        let noise = 1.0 + self.cfg.noise * (self.random() - 0.5);
        let m = (magnitude * noise).clamp(0.05, 1.0);
        let raw = self.cfg.deadzone + (1.0 - self.cfg.deadzone) * m;
        match d {
            Direction::Up => Stick::new(0.0, raw),
            Direction::Down => Stick::new(0.0, -raw),
            Direction::Left => Stick::new(-raw, 0.0),
            Direction::Right => Stick::new(raw, 0.0),
        }
    }

    /// What to do now.
    pub fn decide(&mut self, now: Time, session: &Session) -> Act {
        let Some(arm) = session.arm_state() else {
            return Act::Stick(Stick::NEUTRAL);
        };
        let mode = session.mode();
        if self.last_mode != Some(mode) {
            // A new mode takes a moment to read.
            if self.last_mode.is_some() {
                self.resume_at = self
                    .resume_at
                    .max(now + Duration::from_millis(self.cfg.reaction_ms));
            }
            self.last_mode = Some(mode);
        }
        loop {
            let Some(step) = self.plan.get(self.step).cloned() else {
                self.wanted = None;
                return Act::Done;
            };
            let goal = *self
                .goal
                .get_or_insert_with(|| Participant::goal_for(&step, session, &arm.pose));
            match self.next_action(&goal, &arm.pose, arm.gripper) {
                None => {
                    self.step += 1;
                    self.goal = None;
                    self.axis = None;
                    self.resume_at = now + Duration::from_millis(self.cfg.reaction_ms);
                }
                Some((action, magnitude)) => {
                    self.wanted = Some(action);
                    if now < self.resume_at {
                        return Act::Stick(Stick::NEUTRAL);
                    }
                    if let Some(d) = Direction::ALL
                        .into_iter()
                        .find(|d| mode.get(*d) == Some(action))
                    {
                        self.waiting_since = None;
                        return Act::Stick(self.stick(d, magnitude));
                    }
                    return self.switch(now, action);
                }
            }
        }
    }

    fn switch(&mut self, now: Time, action: Action) -> Act {
        if self.automatic {
            let since = *self.waiting_since.get_or_insert(now);
            if now.saturating_sub(since) < Duration::from_millis(self.cfg.patience_ms) {
                // Let go and wait: the pause asks the method for a new mode.
                return Act::Stick(Stick::NEUTRAL);
            }
        }
        let gap = Duration::from_millis(self.cfg.press_gap_ms);
        if self.last_press.is_some_and(|t| now.saturating_sub(t) < gap) {
            return Act::Stick(Stick::NEUTRAL);
        }
        self.last_press = Some(now);
        if self.grouped {
            Act::CycleGroup
        } else {
            Act::DPad(action.direction())
        }
    }
}
