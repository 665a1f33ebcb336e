//! Shadow methods, as the paper's shadow mode ran them: other methods beside the live one on
//! the same trial. At each of the live method's prediction points every shadow method decides
//! on the same state, with a mode of its own; when the participant next moves, each direction
//! they use whose action a shadow method's mode lacks is a correction counted for that method
//! and fed to its learning, as the participant's own correction would have been.
//!
//! [`Shadow`] is that logic — one method's mode, what the participant last executed with it,
//! its count, and how a correction is derived from a movement ([`used`], [`Shadow::on_movement`])
//! — shared by the live session (`lams run --shadow`, the rest of this file) and the offline
//! replay of logs (`sim::shadow`). Live, a shadow method asks the LLM through effects of its
//! own (`Effect::Ask` on a shadow [`Lane`](super::Lane)), which come after the live
//! method's and never change what the live method does, shows or logs: shadow methods write
//! only their own records (`shadow-start`, `shadow-prediction`, `shadow-correction`).

use super::methods::{Context, Correction, Decision, Method, ModeSwitcher, RulesError, Trigger};
use super::record::{LogRecord, RequestKind};
use super::{Effect, Lane, LlmFailure, RequestId, Session, ms};
use crate::arm::ArmState;
use crate::core::learning::Learning;
use crate::core::prompt::Prompt;
use crate::core::scene::Scene;
use crate::core::selection::Prediction;
use crate::core::task::Task;
use crate::core::{Action, Direction, Mode, Stick, Time};

/// The trial as a shadow method is told of it at a moment: the live session's context without
/// the live method's mode and what was executed with it (each shadow method has its own).
#[derive(Clone, Copy)]
pub struct Moment<'a> {
    pub now: Time,
    pub task: &'a Task,
    pub scene: &'a Scene,
    pub arm: Option<&'a ArmState>,
}

/// An LLM call a shadow method's decision asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    /// A mode: the answer goes to [`Shadow::on_prediction`].
    Mode(Prompt),
    /// A rule rewrite: the answer goes to [`Shadow::on_rules_written`].
    Rules(Prompt),
}

/// One shadow method: its switcher, the mode as it would have set it, and its count.
pub struct Shadow {
    switcher: Box<dyn ModeSwitcher>,
    mode: Mode,
    /// Per direction, the action the participant last executed with this method's mode since
    /// its last automatic switch (the second-choice rule reads it, as in a session).
    last_executed: [Option<Action>; 4],
    corrections: u32,
}

/// What the participant used at a stick reading: the direction it pushes most, and the action
/// the live mode has there. `None` for a neutral stick or a direction without an action.
pub fn used(live: &Mode, x: f64, y: f64) -> Option<(Direction, Action)> {
    let d = pushed(x, y)?;
    live.get(d).map(|a| (d, a))
}

/// The direction a stick reading pushes most, if it pushes at all.
fn pushed(x: f64, y: f64) -> Option<Direction> {
    if x == 0.0 && y == 0.0 {
        return None;
    }
    Some(if y.abs() >= x.abs() {
        if y > 0.0 {
            Direction::Up
        } else {
            Direction::Down
        }
    } else if x < 0.0 {
        Direction::Left
    } else {
        Direction::Right
    })
}

impl Shadow {
    pub fn new(switcher: Box<dyn ModeSwitcher>) -> Shadow {
        Shadow {
            mode: switcher.start_mode(),
            switcher,
            last_executed: [None; 4],
            corrections: 0,
        }
    }

    pub fn method(&self) -> Method {
        self.switcher.method()
    }

    /// The mode as the method would have set it.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The corrections counted for the method so far.
    pub fn corrections(&self) -> u32 {
        self.corrections
    }

    /// Calls the switcher with the context of `at`, this method's own mode and executed actions.
    fn with_context<R>(
        &mut self,
        at: &Moment,
        f: impl FnOnce(&mut dyn ModeSwitcher, &Context) -> R,
    ) -> R {
        let cx = Context {
            now: at.now,
            task: at.task,
            scene: at.scene,
            arm: at.arm,
            mode: &self.mode,
            last_executed: &self.last_executed,
        };
        f(self.switcher.as_mut(), &cx)
    }

    /// A prediction point of the live method: what this method decides there.
    pub fn on_trigger(&mut self, at: &Moment, trigger: &Trigger) -> Decision {
        self.with_context(at, |s, cx| s.on_trigger(cx, trigger))
    }

    /// The LLM's answer to this method's mode request.
    pub fn on_prediction(&mut self, at: &Moment, prediction: &Prediction) -> Decision {
        self.with_context(at, |s, cx| s.on_prediction(cx, prediction))
    }

    /// The rule writer's answer to this method's rule request.
    pub fn on_rules_written(&mut self, at: &Moment, text: &str) -> Result<(), RulesError> {
        self.with_context(at, |s, cx| s.on_rules_written(cx, text))
    }

    /// Takes `decision`: a switch sets the method's mode at once (a new automatic mode, so what
    /// the participant executed before no longer counts as just executed); what is left to do
    /// is the LLM call it asks for, if any.
    pub fn take(&mut self, decision: Decision) -> Option<Call> {
        match decision {
            Decision::Keep => None,
            Decision::Switch { mode, initiators } => {
                self.mode = mode;
                if initiators.iter().all(|i| !i.is_user()) {
                    self.last_executed = [None; 4];
                }
                None
            }
            Decision::Ask(prompt) => Some(Call::Mode(prompt)),
            Decision::WriteRules(prompt) => Some(Call::Rules(prompt)),
        }
    }

    /// The participant moved, using `action` in `direction` (see [`used`]). If this method's mode
    /// lacks it there, that is a correction the participant would have made: counted, the mode
    /// changed to it, and handed to the method's learning. Returns the correction and the call
    /// the method's learning asks for (its rule writing), if any.
    pub fn on_movement(
        &mut self,
        at: &Moment,
        direction: Direction,
        action: Action,
    ) -> Option<(Correction, Option<Call>)> {
        let before = self.mode;
        self.last_executed[direction.index()] = Some(action);
        if before.get(direction) == Some(action) {
            return None;
        }
        self.corrections += 1;
        let mut after = before;
        after.set(direction, Some(action));
        let correction = Correction {
            before,
            after,
            changed: vec![(direction, Some(action))],
        };
        self.mode = after;
        let decision = self.with_context(at, |s, cx| s.on_correction(cx, &correction));
        let call = self.take(decision);
        Some((correction, call))
    }

    /// What the method learned, when it changed since the last call.
    pub fn take_learning(&mut self) -> Option<Learning> {
        self.switcher.take_learning()
    }
}

/// The shadow methods of a live session, and the ids of their requests (their own, apart from
/// the live method's).
pub(super) struct Shadows {
    pub(super) list: Vec<LiveShadow>,
    pub(super) next_request: RequestId,
}

impl Default for Shadows {
    fn default() -> Shadows {
        Shadows {
            list: Vec::new(),
            next_request: 1,
        }
    }
}

impl Shadows {
    /// The next request's id.
    fn next_id(&mut self) -> RequestId {
        let id = self.next_request;
        self.next_request += 1;
        id
    }
}

/// A shadow method in a live session, with its LLM calls in flight.
pub(super) struct LiveShadow {
    shadow: Shadow,
    /// The mode decision of the last prediction point, until it is applied or dropped.
    pending: Option<Pending>,
    /// The rule-writing request in flight.
    rules: Option<RequestId>,
}

/// A shadow method's mode decision on its way: a request out, or an answer (or a decision made
/// at once) waiting for the live method's pause mark.
struct Pending {
    /// The request, if the decision needs the LLM.
    id: Option<RequestId>,
    /// Applied no earlier than this: when the live method's own answer would be.
    apply_at: Time,
    /// A decision made without a call.
    decided: Option<Decision>,
    answer: Option<Prediction>,
}

impl Pending {
    fn latency_ms(&self) -> Option<u64> {
        self.answer.as_ref().map(|p| p.latency.as_millis() as u64)
    }
}

/// Why a shadow decision was not used, as its `shadow-prediction` record says.
const LATE: &str = "late: the participant moved before it was applied";
const SUPERSEDED: &str = "superseded: the next prediction point came first";

/// The trial as shadow methods are told of it, borrowing the session's fields one by one so
/// the shadows can be borrowed mutably beside it.
macro_rules! moment {
    ($s:ident) => {
        Moment {
            now: $s.now,
            task: &$s.setup.task,
            scene: &$s.scene,
            arm: $s.arm.state.as_ref(),
        }
    };
}

impl Session {
    /// Runs `switchers` as shadow methods beside the live one (`lams run --shadow`).
    pub fn with_shadows(mut self, switchers: Vec<Box<dyn ModeSwitcher>>) -> Session {
        self.shadows.list = switchers
            .into_iter()
            .map(|s| LiveShadow {
                shadow: Shadow::new(s),
                pending: None,
                rules: None,
            })
            .collect();
        self
    }

    /// The shadow methods, each with its mode and count.
    pub fn shadows(&self) -> impl Iterator<Item = &Shadow> {
        self.shadows.list.iter().map(|s| &s.shadow)
    }

    /// The trial started: each shadow method's start, for the record.
    pub(super) fn shadows_start(&mut self, fx: &mut Vec<Effect>) {
        for s in &self.shadows.list {
            fx.push(Effect::Log(LogRecord::ShadowStart {
                at_ms: ms(self.now),
                method: s.shadow.method(),
                mode: s.shadow.mode(),
            }));
        }
    }

    /// A prediction point of the live method (after the live method was asked): each shadow
    /// method decides on the same state; a decision of the last point still on its way is
    /// superseded. What they decide takes effect no earlier than `apply_at`, as the live one's.
    pub(super) fn shadows_trigger(
        &mut self,
        trigger: &Trigger,
        apply_at: Time,
        fx: &mut Vec<Effect>,
    ) {
        for i in 0..self.shadows.list.len() {
            self.drop_shadow_pending(i, SUPERSEDED, fx);
            let at = moment!(self);
            let s = &mut self.shadows.list[i];
            let decision = s.shadow.on_trigger(&at, trigger);
            match decision {
                Decision::Keep => {}
                Decision::Ask(prompt) => {
                    let id = self.shadows.next_request;
                    self.shadows.next_request += 1;
                    fx.push(Effect::Ask {
                        lane: Lane::Shadow(s.shadow.method()),
                        id,
                        kind: RequestKind::Mode,
                        prompt,
                    });
                    s.pending = Some(Pending {
                        id: Some(id),
                        apply_at,
                        decided: None,
                        answer: None,
                    });
                }
                d @ Decision::Switch { .. } => {
                    s.pending = Some(Pending {
                        id: None,
                        apply_at,
                        decided: Some(d),
                        answer: None,
                    })
                }
                Decision::WriteRules(prompt) => self.shadow_call(i, Call::Rules(prompt), fx),
            }
        }
        self.shadows_apply_due(fx);
    }

    /// The participant is moving: decisions still on their way are for a state they have
    /// left, as the live method's are.
    pub(super) fn shadows_leave_state(&mut self, fx: &mut Vec<Effect>) {
        for i in 0..self.shadows.list.len() {
            self.drop_shadow_pending(i, LATE, fx);
        }
    }

    /// Drops shadow `i`'s pending decision, cancelling its request, and records why.
    fn drop_shadow_pending(&mut self, i: usize, why: &str, fx: &mut Vec<Effect>) {
        let s = &mut self.shadows.list[i];
        let Some(p) = s.pending.take() else {
            return;
        };
        if let Some(id) = p.id
            && p.answer.is_none()
        {
            fx.push(Effect::Cancel {
                lane: Lane::Shadow(s.shadow.method()),
                id,
            });
        }
        fx.push(Effect::Log(LogRecord::ShadowPrediction {
            at_ms: ms(self.now),
            method: s.shadow.method(),
            mode: None,
            latency_ms: p.latency_ms(),
            error: Some(why.to_string()),
        }));
    }

    /// A stick record while moving: for each shadow method, a correction where its mode lacks
    /// what the participant used.
    pub(super) fn shadows_moved(&mut self, stick: Stick, fx: &mut Vec<Effect>) {
        let Some((direction, action)) = used(&self.book.mode, stick.x, stick.y) else {
            return;
        };
        for i in 0..self.shadows.list.len() {
            let at = moment!(self);
            let s = &mut self.shadows.list[i];
            let Some((_, call)) = s.shadow.on_movement(&at, direction, action) else {
                continue;
            };
            fx.push(Effect::Log(LogRecord::ShadowCorrection {
                at_ms: ms(self.now),
                method: s.shadow.method(),
                directions: vec![direction],
                actions: vec![action],
                total: s.shadow.corrections(),
            }));
            if let Some(call) = call {
                self.shadow_call(i, call, fx);
            }
            self.save_shadow_learning(i, fx);
        }
    }

    /// Sends shadow `i`'s LLM call. A mode request outside a prediction point is applied when it
    /// comes; a new rule request supersedes the one out (its prompt holds every example).
    fn shadow_call(&mut self, i: usize, call: Call, fx: &mut Vec<Effect>) {
        let id = self.shadows.next_id();
        let lane = Lane::Shadow(self.shadows.list[i].shadow.method());
        match call {
            Call::Mode(prompt) => {
                self.drop_shadow_pending(i, SUPERSEDED, fx);
                fx.push(Effect::Ask {
                    lane,
                    id,
                    kind: RequestKind::Mode,
                    prompt,
                });
                self.shadows.list[i].pending = Some(Pending {
                    id: Some(id),
                    apply_at: self.now,
                    decided: None,
                    answer: None,
                });
            }
            Call::Rules(prompt) => {
                if let Some(old) = self.shadows.list[i].rules.replace(id) {
                    fx.push(Effect::Cancel { lane, id: old });
                }
                fx.push(Effect::Ask {
                    lane,
                    id,
                    kind: RequestKind::Rules,
                    prompt,
                });
            }
        }
    }

    pub(super) fn on_shadow_predicted(
        &mut self,
        method: Method,
        id: RequestId,
        result: Result<Prediction, LlmFailure>,
        fx: &mut Vec<Effect>,
    ) {
        // An answer to a request since cancelled (the cancel came too late to stop it) is gone.
        let Some(i) = self.shadows.list.iter().position(|s| {
            s.shadow.method() == method
                && s.pending
                    .as_ref()
                    .is_some_and(|p| p.id == Some(id) && p.answer.is_none())
        }) else {
            return;
        };
        match result {
            Err(e) => {
                let s = &mut self.shadows.list[i];
                s.pending = None;
                fx.push(Effect::Log(LogRecord::ShadowPrediction {
                    at_ms: ms(self.now),
                    method: s.shadow.method(),
                    mode: None,
                    latency_ms: None,
                    error: Some(e.to_string()),
                }));
            }
            Ok(prediction) => {
                if let Some(p) = self.shadows.list[i].pending.as_mut() {
                    p.answer = Some(prediction);
                }
                self.shadows_apply_due(fx);
            }
        }
    }

    /// Applies the shadow decisions whose time has come (the stick is at rest: one made while
    /// moving was dropped when the movement began).
    pub(super) fn shadows_apply_due(&mut self, fx: &mut Vec<Effect>) {
        if self.gate.moving {
            return;
        }
        for i in 0..self.shadows.list.len() {
            let due = self.shadows.list[i].pending.as_ref().is_some_and(|p| {
                self.now >= p.apply_at && (p.decided.is_some() || p.answer.is_some())
            });
            if !due {
                continue;
            }
            let at = moment!(self);
            let s = &mut self.shadows.list[i];
            let Some(p) = s.pending.take() else {
                continue;
            };
            let latency_ms = p.latency_ms();
            let decision = match (p.decided, p.answer) {
                (Some(d), _) => d,
                (None, Some(prediction)) => s.shadow.on_prediction(&at, &prediction),
                (None, None) => Decision::Keep,
            };
            let call = s.shadow.take(decision);
            fx.push(Effect::Log(LogRecord::ShadowPrediction {
                at_ms: ms(self.now),
                method: s.shadow.method(),
                mode: Some(s.shadow.mode()),
                latency_ms,
                error: None,
            }));
            if let Some(call) = call {
                self.shadow_call(i, call, fx);
            }
        }
    }

    pub(super) fn on_shadow_rules_written(
        &mut self,
        method: Method,
        id: RequestId,
        result: Result<String, LlmFailure>,
        fx: &mut Vec<Effect>,
    ) {
        let Some(i) = self
            .shadows
            .list
            .iter()
            .position(|s| s.shadow.method() == method && s.rules == Some(id))
        else {
            return;
        };
        let at = moment!(self);
        let s = &mut self.shadows.list[i];
        s.rules = None;
        let method = s.shadow.method();
        // The rules stay as they were; the shadow method is not on any screen, so the log of
        // the runtime says why.
        match result.map(|text| s.shadow.on_rules_written(&at, &text)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!("shadow {method}: rule writing: {e}"),
            Err(e) => tracing::warn!("shadow {method}: rule writing failed: {e}"),
        }
        self.save_shadow_learning(i, fx);
    }

    fn save_shadow_learning(&mut self, i: usize, fx: &mut Vec<Effect>) {
        let s = &mut self.shadows.list[i];
        if let Some(learning) = s.shadow.take_learning() {
            fx.push(Effect::Save {
                owner: Lane::Shadow(s.shadow.method()),
                learning,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::Initiator;
    use crate::session::methods::{MethodSetup, method};

    fn moment_of<R>(f: impl FnOnce(&Moment) -> R) -> R {
        let task = Task::load("water-pouring", None).unwrap();
        let scene = task.scene(0).unwrap();
        f(&Moment {
            now: Time::ZERO,
            task: &task,
            scene: &scene,
            arm: None,
        })
    }

    fn shadow(m: Method) -> Shadow {
        Shadow::new(method(m, &MethodSetup::default()).unwrap())
    }

    #[test]
    fn the_direction_used_is_the_strongest_push_with_the_live_modes_action_there() {
        let live = Mode::TRANSLATE;
        assert_eq!(used(&live, 0.0, 0.0), None);
        assert_eq!(
            used(&live, 0.1, -1.0),
            Some((Direction::Down, Action::MoveBackward))
        );
        assert_eq!(
            used(&live, -0.6, 0.5),
            Some((Direction::Left, Action::MoveLeft))
        );
        // A tie goes to up or down.
        assert_eq!(
            used(&live, 0.5, 0.5),
            Some((Direction::Up, Action::MoveForward))
        );
        let mut gripper = live;
        gripper.set(Direction::Left, None);
        assert_eq!(used(&gripper, -1.0, 0.0), None, "no action there");
    }

    #[test]
    fn a_movement_the_mode_lacks_is_one_correction_per_direction_and_changes_the_mode() {
        moment_of(|at| {
            let mut s = shadow(Method::Manual);
            // What the mode has: nothing to count.
            assert!(
                s.on_movement(at, Direction::Up, Action::MoveForward)
                    .is_none()
            );
            let (c, call) = s
                .on_movement(at, Direction::Up, Action::PitchUp)
                .expect("a correction");
            assert_eq!(c.before, Mode::TRANSLATE);
            assert_eq!(c.after.get(Direction::Up), Some(Action::PitchUp));
            assert_eq!(c.changed, vec![(Direction::Up, Some(Action::PitchUp))]);
            assert_eq!(call, None, "manual learns nothing");
            // The mode now has it: the same push again is no second correction.
            assert!(s.on_movement(at, Direction::Up, Action::PitchUp).is_none());
            assert!(
                s.on_movement(at, Direction::Left, Action::YawLeft)
                    .is_some()
            );
            assert_eq!(s.corrections(), 2);
            assert_eq!(s.mode().get(Direction::Left), Some(Action::YawLeft));
        })
    }

    #[test]
    fn a_correction_reaches_the_methods_learning_and_asks_for_rules() {
        moment_of(|at| {
            let mut s = shadow(Method::NumState);
            let Decision::Ask(_) = s.on_trigger(at, &Trigger::TaskStart) else {
                panic!("an LLM method asks at task start")
            };
            let (_, call) = s
                .on_movement(at, Direction::Up, Action::MoveUp)
                .expect("a correction");
            assert!(matches!(call, Some(Call::Rules(_))), "{call:?}");
            let learning = s.take_learning().expect("an example");
            assert_eq!(
                learning.examples[0].corrections,
                vec![(Direction::Up, Action::MoveUp)]
            );
            // Direct-Examples learns without rule writing.
            let mut d = shadow(Method::DirectExamples);
            let _ = d.on_trigger(at, &Trigger::TaskStart);
            let (_, call) = d.on_movement(at, Direction::Up, Action::MoveUp).unwrap();
            assert_eq!(call, None);
            assert_eq!(d.take_learning().unwrap().examples.len(), 1);
        })
    }

    #[test]
    fn an_automatic_switch_sets_the_mode_and_forgets_what_was_executed() {
        moment_of(|at| {
            let mut s = shadow(Method::Lams);
            s.on_movement(at, Direction::Up, Action::MoveForward);
            assert_eq!(s.last_executed[0], Some(Action::MoveForward));
            let mut m = Mode::TRANSLATE;
            m.set(Direction::Up, Some(Action::MoveUp));
            assert_eq!(s.take(Decision::switch(m, Initiator::Llm)), None);
            assert_eq!(s.mode(), m);
            assert_eq!(s.last_executed, [None; 4]);
            assert_eq!(s.corrections(), 0, "a switch is no correction");
        })
    }
}
