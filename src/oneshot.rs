//! `lams predict`: one prediction for a stated situation, as JSON, for debugging prompts and
//! for scripting. It runs the method exactly as a session would at the task-start trigger.

use crate::arm::ArmState;
use crate::core::scene::Scene;
use crate::core::selection::{Distribution, Prediction};
use crate::core::{Action, Direction, Mode, Pose, Twist};
use crate::llm::LlmClient;
use crate::prompt::Prompt;
use crate::session::switcher::{Context, Decision, MethodSetup, Trigger, method};
use crate::store::task::Task;
use serde_json::{Map, Value, json};
use std::time::Duration;

/// The situation to predict for.
pub struct Situation {
    pub task: Task,
    pub layout: usize,
    /// End-effector pose (Kinova's cm and degrees); default: the task's start.
    pub pose: Option<[f64; 6]>,
    /// Gripper position 0 (open) to 1 (closed); default: the task's start, or closed when
    /// holding.
    pub gripper: Option<f64>,
    /// An object in the gripper.
    pub held: Option<String>,
}

impl Situation {
    /// The scene and the arm's state it describes.
    pub fn build(&self) -> Result<(Scene, ArmState), String> {
        let mut scene = self.task.scene(self.layout).map_err(|e| e.to_string())?;
        let pose = self.pose.map_or(self.task.start, Pose::from_kinova);
        let mut gripper = self.gripper.unwrap_or(self.task.start_gripper);
        if let Some(name) = &self.held {
            let obj = scene.object(name).ok_or_else(|| {
                let names: Vec<&str> = scene.objects().iter().map(|o| o.name.as_str()).collect();
                format!(
                    "no object '{name}' in task '{}'; objects: {}",
                    self.task.name,
                    names.join(", ")
                )
            })?;
            if !obj.graspable {
                return Err(format!("the {name} cannot be held: it is not graspable"));
            }
            // Grasp it where it stands, then carry it to the pose: the scene's own rules.
            let at = obj.pose;
            scene.update(&at, 0.0);
            scene.update(&at, 1.0);
            scene.update(&pose, 1.0);
            if self.gripper.is_none() {
                gripper = 1.0;
            }
            scene.update(&pose, gripper);
        } else {
            scene.update(&pose, gripper);
        }
        let state = ArmState {
            time: Duration::ZERO,
            pose,
            gripper,
            twist: Twist::ZERO,
            faults: vec![],
        };
        Ok((scene, state))
    }
}

/// Runs the method once and returns METHOD's JSON answer shape:
/// `{"mode": {...}, "probabilities": {...}, "latency_ms": …, "errors": [...]}`.
pub async fn predict(
    situation: &Situation,
    method_name: &str,
    setup: &MethodSetup,
    llm: &Result<LlmClient, String>,
    mut show_prompt: impl FnMut(&Prompt),
) -> Result<Value, String> {
    let (scene, arm) = situation.build()?;
    let mut switcher = method(method_name, setup)?;
    let start = switcher.start_mode();
    let context = Context {
        now: Duration::ZERO,
        task: &situation.task,
        scene: &scene,
        arm: Some(&arm),
        mode: &start,
        last_executed: &[None; 4],
    };
    let mut errors: Vec<String> = Vec::new();
    let mut latency = None;
    let mut prediction: Option<Prediction> = None;
    let decision = match switcher.on_trigger(&context, &Trigger::TaskStart) {
        Decision::Ask(prompt) => {
            show_prompt(&prompt);
            match llm {
                Err(why) => {
                    errors.push(format!("no prediction: {why}"));
                    Decision::Keep
                }
                Ok(client) => match crate::llm::predict::predict(client, &prompt).await {
                    Err(e) => {
                        errors.push(format!("no prediction: {e}"));
                        Decision::Keep
                    }
                    Ok(p) => {
                        latency = Some(p.latency.as_millis() as u64);
                        errors.extend(p.errors.iter().flatten().cloned());
                        let d = switcher.on_prediction(&context, &p);
                        prediction = Some(p);
                        d
                    }
                },
            }
        }
        other => other,
    };
    let mode = match decision {
        Decision::Switch { mode, .. } => mode,
        _ => start,
    };
    let probabilities = prediction
        .map(|p| p.distributions)
        .unwrap_or_else(|| Prediction::certain(&mode).distributions);
    Ok(json!({
        "mode": mode_json(&mode),
        "probabilities": probabilities_json(&probabilities),
        "latency_ms": latency,
        "errors": errors,
    }))
}

fn name(a: Action) -> String {
    a.label().to_lowercase()
}

pub fn mode_json(mode: &Mode) -> Value {
    let mut m = Map::new();
    for d in Direction::ALL {
        m.insert(
            d.name().into(),
            mode.get(d).map_or(Value::Null, |a| Value::String(name(a))),
        );
    }
    Value::Object(m)
}

fn probabilities_json(dists: &[Option<Distribution>; 4]) -> Value {
    let mut m = Map::new();
    for d in Direction::ALL {
        let v = match &dists[d.index()] {
            Some(dist) => {
                let mut inner = Map::new();
                for (a, p) in dist {
                    inner.insert(name(*a), json!(p));
                }
                Value::Object(inner)
            }
            None => Value::Null,
        };
        m.insert(d.name().into(), v);
    }
    Value::Object(m)
}
