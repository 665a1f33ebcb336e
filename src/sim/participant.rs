//! A simulated participant: follows the task's plan of sub-goals, one motion at a time, and
//! switches modes as the method needs: with an automatic method it pauses for the prediction
//! first and corrects with the D-pad only if the mode is still wrong (after its patience);
//! with Grouped Mapping it presses X.
//!
//! People differ, and this one has their strategies as parameters ([`ParticipantConfig`],
//! drawn per person from a population, `sim::population`): how strictly they use up what
//! the current mode offers before switching (`batching`), the residual error they leave
//! uncorrected, whether they do translations before rotations, their reaction, patience and
//! pressing speed, their slips (a wrong D-pad press, an X pressed once too often, a motion
//! that overshoots and needs one back), the plan's variants they take, and a familiarity that
//! grows over a task's trials: fewer slips, quicker reactions, stricter batching. Each choice
//! is drawn from a generator seeded per participant and trial, so runs repeat exactly.

use crate::arm::ArmState;
use crate::core::action::PitchConvention;
use crate::core::grounding::{Axis, offsets};
use crate::core::task::PlanStep;
use crate::core::{Action, Direction, Mode, Pose, Stick, Time};
use crate::session::methods::Switching;
use crate::session::{Method, Session, Switch};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What the participant sees of the session it drives: the arm, the mode, where the task's
/// objects are. The bench's participant looks at the session itself; a live one (the scripted
/// input source, `input::sim`) at the runtime's latest picture of it.
pub trait Sees {
    fn arm_state(&self) -> Option<&ArmState>;
    fn mode(&self) -> Mode;
    /// Where the task's object `name` is now, if the scene has it.
    fn object_pose(&self, name: &str) -> Option<Pose>;
}

impl Sees for Session {
    fn arm_state(&self) -> Option<&ArmState> {
        Session::arm_state(self)
    }
    fn mode(&self) -> Mode {
        Session::mode(self)
    }
    fn object_pose(&self, name: &str) -> Option<Pose> {
        self.scene().object(name).map(|o| o.pose)
    }
}

/// How the participant behaves: one person's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticipantConfig {
    /// Time to react after a step is done or the mode changed, ms (in trial 1).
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
    /// The trial of the task this is (1 for the first): familiarity grows with it.
    pub trial: u32,
    /// How strictly the person uses up what the current mode offers before switching (0: the
    /// motion that most reduces what is left, whatever mode it needs; 1: always a motion the
    /// mode has, while one is needed), in trial 1.
    pub batching: f64,
    /// Residual position error left uncorrected, cm.
    pub tolerance_cm: f64,
    /// Residual orientation error left uncorrected, degrees (per axis).
    pub tolerance_deg: f64,
    /// The person does the translations of a goal before its rotations (else the largest
    /// first).
    pub translations_first: bool,
    /// Chance that a press is a slip, in trial 1: a wrong D-pad direction, or X once too often.
    pub slip: f64,
    /// Chance that a motion overshoots its target (and needs a motion back).
    pub overshoot: f64,
    /// How far an overshoot goes past the target, cm (degrees: three times this).
    pub overshoot_cm: f64,
    /// How much each trial of the task brings the person towards perfect familiarity (0: none;
    /// 1: all at once): slips and reaction time shrink by this share per trial, batching
    /// grows by it.
    pub familiarity: f64,
    /// Driving by switch scanning: the time to react to the highlight reaching the direction
    /// wanted (to press Select or Change once it is there), ms.
    pub scan_reaction_ms: u64,
}

impl Default for ParticipantConfig {
    /// A careful person with no slips: the motion that most reduces what is left, one at a
    /// time, corrected to within 0.5 cm and 1.5°.
    fn default() -> Self {
        ParticipantConfig {
            reaction_ms: 300,
            patience_ms: 1800,
            press_gap_ms: 600,
            noise: 0.0,
            seed: 1,
            deadzone: 0.1,
            pitch: PitchConvention::default(),
            trial: 1,
            batching: 0.0,
            tolerance_cm: 0.5,
            tolerance_deg: 1.5,
            translations_first: false,
            slip: 0.0,
            overshoot: 0.0,
            overshoot_cm: 2.0,
            familiarity: 0.0,
            scan_reaction_ms: 600,
        }
    }
}

impl ParticipantConfig {
    /// How far familiarity has come in this trial: 0 in trial 1, towards 1 after.
    fn familiar(&self) -> f64 {
        1.0 - (1.0 - self.familiarity.clamp(0.0, 1.0)).powi(self.trial.max(1) as i32 - 1)
    }

    /// Batching in this trial.
    fn batching_now(&self) -> f64 {
        let b = self.batching.clamp(0.0, 1.0);
        b + (1.0 - b) * self.familiar()
    }

    /// Slips in this trial.
    fn slip_now(&self) -> f64 {
        self.slip.clamp(0.0, 1.0) * (1.0 - self.familiar())
    }

    /// Reaction time in this trial, ms: down to half with full familiarity.
    fn reaction_now(&self) -> u64 {
        (self.reaction_ms as f64 * (1.0 - 0.5 * self.familiar())).round() as u64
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

/// The largest residual errors a person may leave: well inside the grasp tolerance (5 cm per
/// axis, 15° in all), so a reach still grasps.
const MAX_TOLERANCE_CM: f64 = 2.0;
const MAX_TOLERANCE_DEG: f64 = 6.0;

/// `mode` maps some direction to `action`.
fn has(mode: &Mode, action: Action) -> bool {
    Direction::ALL.iter().any(|d| mode.get(*d) == Some(action))
}

/// The motion in hand: its axis (`Axis::ALL` index), its direction, and, if it overshoots,
/// how far past the target it goes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    axis: usize,
    sign: f64,
    overshoot: Option<f64>,
    /// When an overshooting motion passed its target: it goes on past it for at most
    /// [`OVERSHOOT_MAX`] (a limit of the workspace may stop the arm before).
    passed: Option<Time>,
}

/// One needed switch as the participant met it: the action it pushed next was not in the mode
/// when it let go of the stick. It waited `waited` from letting go until the action was in the
/// mode; `automatic` if the method put it there (no D-pad or X press in between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wait {
    pub at: Time,
    pub action: Action,
    pub waited: Duration,
    pub automatic: bool,
}

/// Since the participant last let go of the stick: when, the mode then, whether it pressed a
/// button since, and when each action the mode did not have then arrived.
#[derive(Debug, Clone)]
struct Settle {
    at: Time,
    mode: Mode,
    pressed: bool,
    arrived: Vec<(Action, Time)>,
}

/// The longest an overshoot goes on past the target.
const OVERSHOOT_MAX: Duration = Duration::from_millis(1500);

pub struct Participant {
    plan: Vec<PlanStep>,
    step: usize,
    goal: Option<Goal>,
    cfg: ParticipantConfig,
    /// How this trial's method has modes switched.
    switching: Switching,
    /// The motion in hand.
    motion: Option<Motion>,
    wanted: Option<Action>,
    waiting_since: Option<Time>,
    last_press: Option<Time>,
    /// X is to be pressed once more by mistake (a slip with Grouped Mapping).
    extra_press: bool,
    resume_at: Time,
    last_mode: Option<Mode>,
    rng: u64,
    /// Whether the last act pushed the stick.
    pushing: bool,
    settle: Option<Settle>,
    waits: Vec<Wait>,
}

impl Participant {
    /// `method`'s traits decide how modes get switched: by hand with the D-pad, by hand with
    /// X, or automatically (pause, then correct). The plan's variants are chosen here, once
    /// for the trial.
    pub fn new(plan: Vec<PlanStep>, method: Method, cfg: ParticipantConfig) -> Participant {
        let mut p = Participant {
            plan: Vec::new(),
            step: 0,
            goal: None,
            cfg,
            switching: method.traits().switching,
            motion: None,
            wanted: None,
            waiting_since: None,
            last_press: None,
            extra_press: false,
            resume_at: Duration::ZERO,
            last_mode: None,
            // splitmix64 first, so neighbouring seeds (participant and trial numbers) start
            // the generator far apart and their first draws do not agree.
            rng: crate::core::splitmix64(&mut { cfg.seed }).max(1),
            pushing: false,
            settle: None,
            waits: Vec::new(),
        };
        p.plan = plan
            .into_iter()
            .filter_map(|step| p.choose_variant(step))
            .collect();
        p
    }

    /// The step as this person does it in this trial, or `None` when they leave it out.
    fn choose_variant(&mut self, step: PlanStep) -> Option<PlanStep> {
        match step {
            PlanStep::Move {
                by_cm,
                or_cm,
                chance,
            } => {
                if self.random() >= chance {
                    return None;
                }
                let options = 1 + or_cm.len();
                let pick = ((self.random() * options as f64) as usize).min(options - 1);
                let by_cm = if pick == 0 { by_cm } else { or_cm[pick - 1] };
                Some(PlanStep::Move {
                    by_cm,
                    or_cm: Vec::new(),
                    chance: 1.0,
                })
            }
            other => Some(other),
        }
    }

    /// The action the participant needs right now (an oracle LLM answers with it).
    pub fn wanted(&self) -> Option<Action> {
        self.wanted
    }

    /// Every needed switch of the trial so far, with how long it kept the participant waiting.
    /// Only observed, never acted on: the participant behaves the same whatever it records.
    pub fn waits(&self) -> &[Wait] {
        &self.waits
    }

    pub fn done(&self) -> bool {
        self.step >= self.plan.len()
    }

    /// The plan as this person does it in this trial (variants chosen).
    pub fn plan(&self) -> &[PlanStep] {
        &self.plan
    }

    fn random(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    fn goal_for(step: &PlanStep, session: &dyn Sees, ee: &Pose) -> Goal {
        match step {
            PlanStep::Reach {
                object,
                offset_cm,
                keep_orientation,
            } => {
                let target = session.object_pose(object).unwrap_or(*ee);
                let p = target.position() + Vector3::from(*offset_cm) / 100.0;
                let r = if *keep_orientation {
                    *ee.rotation()
                } else {
                    *target.rotation()
                };
                Goal::Pose(Pose(Isometry3::from_parts(Translation3::from(p), r)))
            }
            PlanStep::Move { by_cm, .. } => {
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
    /// the goal is reached (to within the person's tolerance).
    fn next_action(
        &mut self,
        now: Time,
        goal: &Goal,
        ee: &Pose,
        gripper: f64,
        mode: &Mode,
    ) -> Option<(Action, f64)> {
        match goal {
            Goal::Gripper { close: true } => {
                (gripper < 0.97).then_some((Action::CloseGripper, 1.0))
            }
            Goal::Gripper { close: false } => {
                (gripper > 0.03).then_some((Action::OpenGripper, 1.0))
            }
            Goal::Pose(target) => {
                let e = offsets(ee, target, self.cfg.pitch);
                let tol_cm = self.cfg.tolerance_cm.clamp(0.2, MAX_TOLERANCE_CM);
                let tol_deg = self.cfg.tolerance_deg.clamp(0.5, MAX_TOLERANCE_DEG);
                let left = |i: usize| {
                    let (done, unit) = if i < 3 {
                        (tol_cm, 5.0)
                    } else {
                        (tol_deg, 15.0)
                    };
                    if e[i].abs() <= done {
                        0.0
                    } else {
                        e[i].abs() / unit
                    }
                };
                let action_for = |i: usize, sign: f64| {
                    let (pos, neg) = Axis::ALL[i].actions();
                    if sign > 0.0 { pos } else { neg }
                };
                // The motion in hand goes on until its target (or, overshooting, past it).
                if let Some(m) = self.motion.as_mut()
                    && m.overshoot.is_some()
                    && m.passed.is_none()
                    && m.sign * e[m.axis] <= 0.0
                {
                    m.passed = Some(now);
                }
                if let Some(m) = self.motion {
                    let going = match (m.overshoot, m.passed) {
                        (Some(_), Some(t)) if now.saturating_sub(t) >= OVERSHOOT_MAX => false,
                        (Some(past), _) => m.sign * e[m.axis] > -past,
                        (None, _) => left(m.axis) > 0.0 && m.sign * e[m.axis] > 0.0,
                    };
                    let available = has(mode, action_for(m.axis, m.sign));
                    // A mode without it: a batching person looks for another motion first.
                    if going && (available || self.cfg.batching_now() == 0.0) {
                        return Some(self.push(m, e[m.axis]));
                    }
                    if !going {
                        self.motion = None;
                    }
                }
                let mut candidates: Vec<usize> = (0..6).filter(|i| left(*i) > 0.0).collect();
                if candidates.is_empty() {
                    self.motion = None;
                    return None;
                }
                let in_mode: Vec<usize> = candidates
                    .iter()
                    .copied()
                    .filter(|i| has(mode, action_for(*i, e[*i])))
                    .collect();
                if let Some(m) = self.motion
                    && candidates.contains(&m.axis)
                    && in_mode.is_empty()
                {
                    // Nothing else here either: keep wanting the motion in hand.
                    return Some(self.push(m, e[m.axis]));
                }
                if !in_mode.is_empty() && self.random() < self.cfg.batching_now() {
                    candidates = in_mode;
                }
                if self.cfg.translations_first && candidates.iter().any(|i| *i < 3) {
                    candidates.retain(|i| *i < 3);
                }
                let axis = candidates
                    .into_iter()
                    .max_by(|a, b| left(*a).total_cmp(&left(*b)))?;
                // An overshoot goes past by at most a third of the motion's length, so a
                // motion back (which may overshoot too) is shorter each time.
                let overshoot = (self.random() < self.cfg.overshoot).then(|| {
                    let past = self.cfg.overshoot_cm.max(0.0);
                    let past = if axis < 3 { past } else { 3.0 * past };
                    past.min(e[axis].abs() / 3.0)
                });
                let m = Motion {
                    axis,
                    sign: e[axis].signum(),
                    overshoot,
                    passed: None,
                };
                self.motion = Some(m);
                Some(self.push(m, e[axis]))
            }
        }
    }

    /// The action of motion `m` and how hard to push with `error` left on its axis: slower
    /// near the target, as people do (an overshoot keeps some speed past it).
    fn push(&self, m: Motion, error: f64) -> (Action, f64) {
        let (pos, neg) = Axis::ALL[m.axis].actions();
        let action = if m.sign > 0.0 { pos } else { neg };
        let scale = if m.axis < 3 { 3.0 } else { 8.0 };
        let near = match m.overshoot {
            Some(past) => (m.sign * error + past) / scale,
            None => error.abs() / scale,
        };
        (action, near.clamp(0.15, 1.0))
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
    pub fn decide(&mut self, now: Time, session: &dyn Sees) -> Act {
        let act = self.act(now, session);
        self.observe(now, session.mode(), act);
        act
    }

    /// Keeps the record of [`Participant::waits`]: a release starts a settle, a mode change
    /// after it notes what arrived, a press marks it manual, and the next push ends it.
    fn observe(&mut self, now: Time, mode: Mode, act: Act) {
        if let Some(s) = self.settle.as_mut() {
            for action in Action::ALL {
                if has(&mode, action)
                    && !has(&s.mode, action)
                    && !s.arrived.iter().any(|(a, _)| *a == action)
                {
                    s.arrived.push((action, now));
                }
            }
        }
        let push = match act {
            Act::Stick(st) if st != Stick::NEUTRAL => self.wanted,
            _ => None,
        };
        match (push, self.pushing) {
            (Some(action), _) => {
                if let Some(s) = self.settle.take()
                    && !has(&s.mode, action)
                {
                    let arrived = s
                        .arrived
                        .iter()
                        .find(|(a, _)| *a == action)
                        .map_or(now, |(_, t)| *t);
                    self.waits.push(Wait {
                        at: s.at,
                        action,
                        waited: arrived.saturating_sub(s.at),
                        automatic: !s.pressed,
                    });
                }
            }
            (None, true) => {
                self.settle = Some(Settle {
                    at: now,
                    mode,
                    pressed: matches!(act, Act::DPad(_) | Act::CycleGroup),
                    arrived: Vec::new(),
                });
            }
            (None, false) => {
                if let Some(s) = self.settle.as_mut()
                    && matches!(act, Act::DPad(_) | Act::CycleGroup)
                {
                    s.pressed = true;
                }
            }
        }
        self.pushing = push.is_some();
    }

    fn act(&mut self, now: Time, session: &dyn Sees) -> Act {
        let Some(arm) = session.arm_state() else {
            return Act::Stick(Stick::NEUTRAL);
        };
        let mode = session.mode();
        if self.last_mode != Some(mode) {
            // A new mode takes a moment to read.
            if self.last_mode.is_some() {
                self.resume_at = self
                    .resume_at
                    .max(now + Duration::from_millis(self.cfg.reaction_now()));
            }
            self.last_mode = Some(mode);
        }
        if self.extra_press {
            let gap = Duration::from_millis(self.cfg.press_gap_ms);
            if self.last_press.is_some_and(|t| now.saturating_sub(t) < gap) {
                return Act::Stick(Stick::NEUTRAL);
            }
            self.extra_press = false;
            self.last_press = Some(now);
            return Act::CycleGroup;
        }
        loop {
            let Some(step) = self.plan.get(self.step).cloned() else {
                self.wanted = None;
                return Act::Done;
            };
            let goal = *self
                .goal
                .get_or_insert_with(|| Participant::goal_for(&step, session, &arm.pose));
            match self.next_action(now, &goal, &arm.pose, arm.gripper, &mode) {
                None => {
                    self.step += 1;
                    self.goal = None;
                    self.motion = None;
                    self.resume_at = now + Duration::from_millis(self.cfg.reaction_now());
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
        if self.switching == Switching::Automatic {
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
        let slip = self.random() < self.cfg.slip_now();
        if self.switching == Switching::Cycle {
            // A slip presses X once too often: round the cycle again.
            self.extra_press = slip;
            Act::CycleGroup
        } else if slip {
            // A neighbouring button by mistake.
            let wrong = Direction::ALL[(action.direction() as usize + 1) % 4];
            Act::DPad(wrong)
        } else {
            Act::DPad(action.direction())
        }
    }
}

/// How long a one-switch user's tap lasts (well under `[scanning] long_press_ms`).
const TAP: Duration = Duration::from_millis(150);

/// The mode change a scanning participant waits to make: of a direction (the D-pad's), or the
/// next group (X's, any highlight will do).
#[derive(Debug, Clone, Copy, PartialEq)]
struct WantedChange {
    direction: Option<Direction>,
    since: Time,
}

/// A participant who drives by switch scanning: the same person as [`Participant`] (whose
/// decisions it carries out), with one or two switches and a reaction to the highlight. To
/// drive a direction it waits for the highlight to reach it, reacts, and holds Select while
/// the person wants that direction; a D-pad press becomes a press of Change (with one switch,
/// a tap of Select) once the highlight is on its direction and the reaction has passed; X
/// becomes one at once after the reaction. While a change waits, the person decides nothing
/// new.
pub struct Scanner {
    reaction: Duration,
    switches: u8,
    /// The D-pad's debounce: a second change on one direction waits for it.
    debounce: Duration,
    held: Option<Direction>,
    wanted: Option<WantedChange>,
    /// A one-switch tap in progress: Select is let go then.
    tap_until: Option<Time>,
    /// Change was pressed in the last period: let go now.
    change_down: bool,
    last_change: Option<Time>,
    /// The highlighted direction, and since when it is there.
    seen: Option<(Direction, Time)>,
}

impl Scanner {
    /// `switches` and `debounce` as configured (`[scanning] switches`, `[control]
    /// dpad_debounce_ms`), the reaction the person's (`scan_reaction_ms`).
    pub fn new(cfg: &ParticipantConfig, switches: u8, debounce: Duration) -> Scanner {
        Scanner {
            reaction: Duration::from_millis(cfg.scan_reaction_ms),
            switches,
            debounce,
            held: None,
            wanted: None,
            tap_until: None,
            change_down: false,
            last_change: None,
            seen: None,
        }
    }

    /// A change waits to be made, or a tap to end: the person decides nothing new.
    pub fn busy(&self) -> bool {
        self.wanted.is_some() || self.tap_until.is_some()
    }

    /// Whether the person has seen the highlight on `d` for their reaction time at `now`.
    fn ready(&self, d: Direction, now: Time) -> bool {
        self.seen
            .is_some_and(|(on, since)| on == d && now >= since + self.reaction)
    }

    /// The switches to press and let go in this control period, with the highlight where the
    /// session shows it and `act` what the person decided (`None` while busy).
    pub fn switches(
        &mut self,
        now: Time,
        highlight: Option<Direction>,
        act: Option<Act>,
    ) -> Vec<(Switch, bool)> {
        if let Some(d) = highlight
            && self.seen.is_none_or(|(on, _)| on != d)
        {
            self.seen = Some((d, now));
        }
        let mut out = Vec::new();
        if self.change_down {
            self.change_down = false;
            out.push((Switch::Change, false));
        }
        if let Some(t) = self.tap_until {
            if now >= t {
                self.tap_until = None;
                out.push((Switch::Select, false));
            }
            return out;
        }
        if let Some(w) = self.wanted {
            let ready = match w.direction {
                Some(d) => self.ready(d, now),
                None => now >= w.since + self.reaction,
            };
            let bounced = self
                .last_change
                .is_some_and(|t| now < t + self.debounce + Duration::from_millis(20));
            if ready && !bounced {
                self.wanted = None;
                self.last_change = Some(now);
                if self.switches >= 2 {
                    out.push((Switch::Change, true));
                    self.change_down = true;
                } else {
                    out.push((Switch::Select, true));
                    self.tap_until = Some(now + TAP);
                }
            }
            return out;
        }
        let release = |held: &mut Option<Direction>, out: &mut Vec<(Switch, bool)>| {
            if held.take().is_some() {
                out.push((Switch::Select, false));
            }
        };
        match act {
            Some(Act::Stick(st)) if !st.is_neutral() => {
                let d = st.pushed()[0].0;
                if self.held == Some(d) {
                    return out;
                }
                release(&mut self.held, &mut out);
                if self.ready(d, now) {
                    self.held = Some(d);
                    out.push((Switch::Select, true));
                }
            }
            Some(Act::DPad(d)) => {
                release(&mut self.held, &mut out);
                self.wanted = Some(WantedChange {
                    direction: Some(d),
                    since: now,
                });
            }
            Some(Act::CycleGroup) => {
                release(&mut self.held, &mut out);
                self.wanted = Some(WantedChange {
                    direction: None,
                    since: now,
                });
            }
            Some(Act::Stick(_)) | Some(Act::Done) | None => release(&mut self.held, &mut out),
        }
        out
    }
}

#[cfg(test)]
mod scanner_tests {
    use super::*;

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
    }

    #[test]
    fn the_scanner_waits_for_the_highlight_and_its_reaction_then_holds_select() {
        let cfg = ParticipantConfig::default();
        let mut s = Scanner::new(&cfg, 2, ms(500));
        let right = Act::Stick(Stick::new(1.0, 0.0));
        assert!(
            s.switches(ms(0), Some(Direction::Up), Some(right))
                .is_empty()
        );
        assert!(
            s.switches(ms(1200), Some(Direction::Right), Some(right))
                .is_empty()
        );
        assert!(
            s.switches(ms(1780), Some(Direction::Right), Some(right))
                .is_empty()
        );
        assert_eq!(
            s.switches(ms(1800), Some(Direction::Right), Some(right)),
            [(Switch::Select, true)],
            "600 ms after the highlight came"
        );
        assert!(
            s.switches(ms(1820), Some(Direction::Right), Some(right))
                .is_empty()
        );
        assert_eq!(
            s.switches(
                ms(3000),
                Some(Direction::Right),
                Some(Act::Stick(Stick::NEUTRAL))
            ),
            [(Switch::Select, false)]
        );
        // A D-pad press: Change once the highlight is on its direction, let go the period after.
        assert!(
            s.switches(
                ms(3020),
                Some(Direction::Right),
                Some(Act::DPad(Direction::Down))
            )
            .is_empty()
        );
        assert!(s.busy());
        assert!(s.switches(ms(4200), Some(Direction::Down), None).is_empty());
        assert_eq!(
            s.switches(ms(4800), Some(Direction::Down), None),
            [(Switch::Change, true)]
        );
        assert_eq!(
            s.switches(ms(4820), Some(Direction::Down), None),
            [(Switch::Change, false)]
        );
        assert!(!s.busy());
    }

    #[test]
    fn with_one_switch_a_change_is_a_tap_of_select() {
        let cfg = ParticipantConfig::default();
        let mut s = Scanner::new(&cfg, 1, ms(500));
        s.switches(
            ms(0),
            Some(Direction::Left),
            Some(Act::DPad(Direction::Left)),
        );
        assert_eq!(
            s.switches(ms(600), Some(Direction::Left), None),
            [(Switch::Select, true)]
        );
        assert!(s.switches(ms(700), Some(Direction::Left), None).is_empty());
        assert_eq!(
            s.switches(ms(760), Some(Direction::Left), None),
            [(Switch::Select, false)]
        );
    }
}
