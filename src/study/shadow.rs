//! `lams shadow`: replays the prediction points of logged trials through other methods. At
//! each point (a `state` record) every shadow method predicts a mode on the logged state; the
//! participant's next movements show the action they really used in each direction, and
//! wherever the method's mode differs a correction is counted — and fed to the method's own
//! learning, as the user's correction would have been.

use crate::arm::ArmState;
use crate::core::scene::{Scene, SceneObject};
use crate::core::selection::Prediction;
use crate::core::{Action, Direction, Mode, Pose, Twist};
use crate::llm::LlmClient;
use crate::session::StateObject;
use crate::session::methods::{
    Context, Correction, Decision, MethodSetup, ModeSwitcher, Trigger, method,
};
use crate::store::task::Task;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One trial replayed: the real count and each shadow method's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadowTrial {
    pub file: PathBuf,
    pub method: String,
    pub real: u64,
    pub estimates: Vec<(String, u32)>,
}

/// Where a shadow method's LLM requests go.
pub trait Oracle {
    fn predict(&mut self, prompt: &crate::core::prompt::Prompt) -> Result<Prediction, String>;
    fn write_rules(&mut self, prompt: &crate::core::prompt::Prompt) -> Result<String, String>;
}

/// A real server, called synchronously.
pub struct Server {
    pub client: LlmClient,
    pub rt: tokio::runtime::Runtime,
}

impl Oracle for Server {
    fn predict(&mut self, prompt: &crate::core::prompt::Prompt) -> Result<Prediction, String> {
        self.rt
            .block_on(crate::llm::predict::predict(&self.client, prompt))
            .map_err(|e| e.to_string())
    }
    fn write_rules(&mut self, prompt: &crate::core::prompt::Prompt) -> Result<String, String> {
        self.rt
            .block_on(crate::llm::predict::write_rules(&self.client, prompt))
            .map_err(|e| e.to_string())
    }
}

struct Shadow {
    name: String,
    switcher: Box<dyn ModeSwitcher>,
    mode: Mode,
    corrections: u32,
}

fn action_of(v: &Value) -> Option<Action> {
    v.as_str().and_then(Action::from_label)
}

fn mode_of(v: &Value) -> Option<Mode> {
    let a = v.as_array()?;
    let mut m = Mode([None; 4]);
    for (i, d) in Direction::ALL.into_iter().enumerate() {
        m.set(d, a.get(i).and_then(action_of));
    }
    Some(m)
}

fn run_decision(s: &mut Shadow, cx: &Context, decision: Decision, oracle: &mut dyn Oracle) {
    match decision {
        Decision::Switch { mode, .. } => s.mode = mode,
        Decision::Ask(prompt) => {
            if let Ok(p) = oracle.predict(&prompt)
                && let Decision::Switch { mode, .. } = s.switcher.on_prediction(cx, &p)
            {
                s.mode = mode;
            }
        }
        Decision::WriteRules(prompt) => {
            if let Ok(text) = oracle.write_rules(&prompt) {
                let _ = s.switcher.on_rules_written(cx, &text);
            }
        }
        Decision::Keep => {}
    }
}

/// What each shadow method has learned so far, by participant, task, logged method and shadow
/// method: a participant's later trials of the same condition start from it, as in a study.
pub type Carried =
    std::collections::HashMap<(String, String, String, String), crate::core::learning::Learning>;

/// Replays one log through `methods`, starting each from what it learned in the participant's
/// earlier trials of the task (`carried`, updated).
pub fn replay(
    path: &Path,
    text: &str,
    methods: &[String],
    setup: &MethodSetup,
    config_dir: Option<&Path>,
    oracle: &mut dyn Oracle,
    carried: &mut Carried,
) -> Result<ShadowTrial, String> {
    let lines: Vec<Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let start = lines
        .first()
        .filter(|l| l["event"] == "log-start")
        .ok_or_else(|| format!("{}: not a session log", path.display()))?;
    let task = Task::load(start["task"].as_str().unwrap_or_default(), config_dir)
        .map_err(|e| e.to_string())?;
    let layout = start["layout"].as_u64().unwrap_or(0) as usize;
    let layout_scene = task.scene(layout).map_err(|e| e.to_string())?;
    let participant = start["participant"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    let logged = start["method"].as_str().unwrap_or_default().to_string();
    let key = |m: &str| {
        (
            participant.clone(),
            task.name.clone(),
            logged.clone(),
            m.to_string(),
        )
    };
    let mut shadows: Vec<Shadow> = methods
        .iter()
        .map(|m| {
            let learning = carried.get(&key(m)).cloned().unwrap_or_default();
            let setup = MethodSetup {
                subtasks: task.subtasks.clone(),
                learning,
                ..setup.clone()
            };
            method(m, &setup).map(|sw| Shadow {
                name: m.clone(),
                mode: sw.start_mode(),
                switcher: sw,
                corrections: 0,
            })
        })
        .collect::<Result<_, _>>()?;
    let mut real_mode = Mode::TRANSLATE;
    let mut real = 0;
    let mut state: Option<(Scene, ArmState)> = None;
    for l in &lines {
        match l["event"].as_str() {
            Some("trial-start") => real_mode = mode_of(&l["mode"]).unwrap_or(real_mode),
            Some("mode-change") => real_mode = mode_of(&l["mode"]).unwrap_or(real_mode),
            Some("manual-switches") => real = l["total"].as_u64().unwrap_or(real),
            Some("trial-end") => real = l["switches"].as_u64().unwrap_or(real),
            Some("state") => {
                let objects: Vec<StateObject> =
                    serde_json::from_value(l["objects"].clone()).unwrap_or_default();
                let now: Vec<SceneObject> = layout_scene
                    .objects()
                    .iter()
                    .map(|o| match objects.iter().find(|s| s.name == o.name) {
                        Some(s) => SceneObject {
                            pose: Pose::from_kinova(s.pose),
                            held: s.held,
                            dropped: s.dropped,
                            ..o.clone()
                        },
                        None => o.clone(),
                    })
                    .collect();
                let scene = Scene::restored(layout_scene.objects().to_vec(), now, task.grasp);
                let pose: [f64; 6] =
                    serde_json::from_value(l["pose"].clone()).unwrap_or(task.start.to_kinova());
                let arm = ArmState {
                    time: Duration::ZERO,
                    pose: Pose::from_kinova(pose),
                    gripper: l["gripper"].as_f64().unwrap_or(0.0),
                    twist: Twist::ZERO,
                    faults: vec![],
                };
                for s in shadows.iter_mut() {
                    let mode = s.mode;
                    let cx = Context {
                        now: Duration::ZERO,
                        task: &task,
                        scene: &scene,
                        arm: Some(&arm),
                        mode: &mode,
                        last_executed: &[None; 4],
                    };
                    let d = s.switcher.on_trigger(&cx, &Trigger::Pause);
                    run_decision(s, &cx, d, oracle);
                }
                state = Some((scene, arm));
            }
            Some("stick") => {
                let (x, y) = (
                    l["x"].as_f64().unwrap_or(0.0),
                    l["y"].as_f64().unwrap_or(0.0),
                );
                if x == 0.0 && y == 0.0 {
                    continue;
                }
                let d = if y.abs() >= x.abs() {
                    if y > 0.0 {
                        Direction::Up
                    } else {
                        Direction::Down
                    }
                } else if x < 0.0 {
                    Direction::Left
                } else {
                    Direction::Right
                };
                let Some(used) = real_mode.get(d) else {
                    continue;
                };
                let Some((scene, arm)) = state.as_ref() else {
                    continue;
                };
                for s in shadows.iter_mut() {
                    if s.mode.get(d) == Some(used) {
                        continue;
                    }
                    // The participant would have corrected this direction here.
                    s.corrections += 1;
                    let mut after = s.mode;
                    after.set(d, Some(used));
                    let correction = Correction {
                        before: s.mode,
                        after,
                        changed: vec![(d, Some(used))],
                    };
                    s.mode = after;
                    let cx = Context {
                        now: Duration::ZERO,
                        task: &task,
                        scene,
                        arm: Some(arm),
                        mode: &after,
                        last_executed: &[None; 4],
                    };
                    let decision = s.switcher.on_correction(&cx, &correction);
                    run_decision(s, &cx, decision, oracle);
                }
            }
            _ => {}
        }
    }
    for s in shadows.iter_mut() {
        if let Some(l) = s.switcher.take_learning() {
            carried.insert(key(&s.name), l);
        }
    }
    Ok(ShadowTrial {
        file: path.to_path_buf(),
        method: start["method"].as_str().unwrap_or_default().to_string(),
        real,
        estimates: shadows
            .into_iter()
            .map(|s| (s.name, s.corrections))
            .collect(),
    })
}

/// No LLM: LLM methods keep their mode (their estimates then count every needed change).
pub struct NoLlm;

impl Oracle for NoLlm {
    fn predict(&mut self, _prompt: &crate::core::prompt::Prompt) -> Result<Prediction, String> {
        Err("no LLM".into())
    }
    fn write_rules(&mut self, _prompt: &crate::core::prompt::Prompt) -> Result<String, String> {
        Err("no LLM".into())
    }
}

/// The trials as a table: the logged method and its real count, then each shadow method's
/// estimate; and each method's mean over the trials.
pub fn render(trials: &[ShadowTrial]) -> String {
    let Some(first) = trials.first() else {
        return "no trials\n".into();
    };
    let names: Vec<&str> = first.estimates.iter().map(|(n, _)| n.as_str()).collect();
    let mut s = format!(
        "| log | method | real |{}\n|---|---|---:|",
        names.iter().map(|n| format!(" {n} |")).collect::<String>()
    );
    s.push_str(&"---:|".repeat(names.len()));
    s.push('\n');
    for t in trials {
        let file = t
            .file
            .file_name()
            .map_or(String::new(), |f| f.to_string_lossy().into_owned());
        s.push_str(&format!("| {file} | {} | {} |", t.method, t.real));
        for (_, c) in &t.estimates {
            s.push_str(&format!(" {c} |"));
        }
        s.push('\n');
    }
    let n = trials.len() as f64;
    let real: f64 = trials.iter().map(|t| t.real as f64).sum::<f64>() / n;
    s.push_str(&format!("| mean of {} | | {real:.2} |", trials.len()));
    for i in 0..names.len() {
        let m: f64 = trials
            .iter()
            .filter_map(|t| t.estimates.get(i))
            .map(|(_, c)| *c as f64)
            .sum::<f64>()
            / n;
        s.push_str(&format!(" {m:.2} |"));
    }
    s.push('\n');
    s
}
