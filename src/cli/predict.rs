//! `lams predict`: one prediction for a stated situation, as JSON, for debugging prompts and
//! for scripting. It runs the method exactly as a session would at the task-start trigger.

use crate::arm::ArmState;
use crate::core::prompt::Prompt;
use crate::core::scene::Scene;
use crate::core::selection::{Distribution, Prediction};
use crate::core::task::Task;
use crate::core::{Action, Direction, Mode, Pose, Twist};
use crate::llm::{LlmClient, NoLlm};
use crate::session::methods::{Context, Decision, Method, MethodSetup, Trigger, method};
use serde_json::{Map, Value, json};
use std::time::Duration;

use super::{CommonArgs, resolve};
use clap::Args;
use color_eyre::eyre::eyre;

/// Why no prediction can be made for a situation.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    #[error("{0}")]
    Task(crate::core::task::TaskError),
    #[error("no object '{name}' in task '{task}'; objects: {objects}")]
    NoObject {
        name: String,
        task: String,
        objects: String,
    },
    #[error("the {0} cannot be held: it is not graspable")]
    NotGraspable(String),
    #[error("{0}")]
    Method(crate::session::methods::MethodError),
}

/// A `--pose` that is not six finite numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("'{part}': {error}")]
    Number {
        part: String,
        error: std::num::ParseFloatError,
    },
    #[error("a pose has 6 numbers, not {0}")]
    Count(usize),
    #[error("a pose's numbers must be finite")]
    NotFinite,
}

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
    pub fn build(&self) -> Result<(Scene, ArmState), PredictError> {
        let mut scene = self.task.scene(self.layout).map_err(PredictError::Task)?;
        let pose = self.pose.map_or(self.task.start, Pose::from_kinova);
        let mut gripper = self.gripper.unwrap_or(self.task.start_gripper);
        if let Some(name) = &self.held {
            let obj = scene.object(name).ok_or_else(|| {
                let names: Vec<&str> = scene.objects().iter().map(|o| o.name.as_str()).collect();
                PredictError::NoObject {
                    name: name.clone(),
                    task: self.task.name.clone(),
                    objects: names.join(", "),
                }
            })?;
            if !obj.graspable {
                return Err(PredictError::NotGraspable(name.clone()));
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

/// The method's view of `situation` at the task's start, in its start mode.
fn at_start<'a>(
    situation: &'a Situation,
    scene: &'a Scene,
    arm: &'a ArmState,
    start: &'a Mode,
) -> Context<'a> {
    Context {
        now: Duration::ZERO,
        task: &situation.task,
        scene,
        arm: Some(arm),
        mode: start,
        last_executed: &[None; 4],
    }
}

/// The prompt the method sends at the task-start trigger in `situation`, or `None` when it asks
/// no LLM there (the pre-flight's test prediction asks this).
pub fn start_prompt(
    situation: &Situation,
    method_name: Method,
    setup: &MethodSetup,
) -> Result<Option<Prompt>, PredictError> {
    let (scene, arm) = situation.build()?;
    let mut switcher = method(method_name, setup).map_err(PredictError::Method)?;
    let start = switcher.start_mode();
    let context = at_start(situation, &scene, &arm, &start);
    Ok(match switcher.on_trigger(&context, &Trigger::TaskStart) {
        Decision::Ask(prompt) => Some(prompt),
        _ => None,
    })
}

/// Runs the method once and returns the JSON shape `lams predict` prints:
/// `{"mode": {...}, "probabilities": {...}, "latency_ms": …, "errors": [...]}`.
pub async fn predict(
    situation: &Situation,
    method_name: Method,
    setup: &MethodSetup,
    llm: &Result<LlmClient, NoLlm>,
    mut show_prompt: impl FnMut(&Prompt),
) -> Result<Value, PredictError> {
    let (scene, arm) = situation.build()?;
    let mut switcher = method(method_name, setup).map_err(PredictError::Method)?;
    let start = switcher.start_mode();
    let context = at_start(situation, &scene, &arm, &start);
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

#[derive(Args, Clone)]
pub struct PredictArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// End-effector pose "x,y,z,theta_x,theta_y,theta_z" in cm and degrees (default: the
    /// task's start).
    #[arg(long, value_name = "X,Y,Z,TX,TY,TZ", value_parser = parse_pose, allow_hyphen_values = true)]
    pub pose: Option<[f64; 6]>,
    /// Gripper position, 0 = open to 1 = closed.
    #[arg(long)]
    pub gripper: Option<f64>,
    /// The object in the gripper.
    #[arg(long, value_name = "OBJECT")]
    pub held: Option<String>,
    /// Print the exact prompt on stderr.
    #[arg(long)]
    pub show_prompt: bool,
}

pub fn parse_pose(s: &str) -> Result<[f64; 6], PoseError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim().parse::<f64>().map_err(|error| PoseError::Number {
                part: p.to_string(),
                error,
            })
        })
        .collect::<Result<_, _>>()?;
    let arr: [f64; 6] = v
        .try_into()
        .map_err(|v: Vec<f64>| PoseError::Count(v.len()))?;
    if arr.iter().any(|x| !x.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    Ok(arr)
}

/// The method `lams predict` runs without `--method`: the config's method is for sessions, and
/// a method that asks no LLM would print its start mode as if it were an answer.
pub const DEFAULT_METHOD: Method = Method::Lams;

pub fn run(mut args: PredictArgs) -> color_eyre::eyre::Result<()> {
    let method = args.common.method.unwrap_or(DEFAULT_METHOD);
    if !method.uses_llm() {
        let asking: Vec<&str> = Method::ALL
            .iter()
            .filter(|m| m.uses_llm())
            .map(|m| m.name())
            .collect();
        return Err(eyre!(
            "--method {} asks no LLM, so there is nothing to predict; use one that does: {} \
             (default: {})",
            method.name(),
            asking.join(", "),
            DEFAULT_METHOD.name()
        ));
    }
    args.common.method = Some(method);
    let r = resolve(&args.common)?;
    for n in &r.notices {
        eprintln!("lams: {n}");
    }
    let situation = Situation {
        task: r.task,
        layout: r.layout,
        pose: args.pose,
        gripper: args.gripper,
        held: args.held,
    };
    let show = args.show_prompt;
    let rt = crate::runtime::current_thread()?;
    let answer = rt
        .block_on(predict(
            &situation,
            r.method,
            &r.method_setup,
            &r.llm,
            |p| {
                if show {
                    eprintln!("--- system ---\n{}\n--- user ---\n{}", p.system, p.user);
                }
            },
        ))
        .map_err(|e| eyre!(e))?;
    outln!("{}", serde_json::to_string_pretty(&answer)?);
    Ok(())
}
