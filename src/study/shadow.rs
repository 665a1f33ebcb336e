//! `lams shadow`: replays the prediction points of logged trials through other methods. At
//! each point (a `state` record) every shadow method predicts a mode on the logged state; the
//! participant's next movements show the action they really used in each direction, and
//! wherever the method's mode differs a correction is counted — and fed to the method's own
//! learning, as the user's correction would have been.

use crate::arm::ArmState;
use crate::core::learning::Learning;
use crate::core::scene::{Scene, SceneObject};
use crate::core::task::{Task, TaskError};
use crate::core::{Direction, Mode, Pose, Twist};
use crate::session::methods::{
    Context, Correction, Decision, Method, MethodError, MethodSetup, ModeSwitcher, Trigger, method,
};
use crate::session::record::{HeaderError, LogRecord, read_header};
use crate::study::lockstep::Responder;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One trial replayed: the real count and each shadow method's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadowTrial {
    pub file: PathBuf,
    /// The logged method, as the log names it.
    pub method: String,
    pub real: u64,
    pub estimates: Vec<(Method, u32)>,
}

/// Why a log cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ShadowError {
    #[error("{}: not a session log: {source}", path.display())]
    NotALog { path: PathBuf, source: HeaderError },
    #[error(transparent)]
    Task(#[from] TaskError),
    #[error(transparent)]
    Method(#[from] MethodError),
}

struct Shadow {
    method: Method,
    switcher: Box<dyn ModeSwitcher>,
    mode: Mode,
    corrections: u32,
}

/// Performs a shadow method's decision at once: its LLM requests are answered by `llm` (a
/// failed one keeps the mode, as in a session).
fn run_decision(s: &mut Shadow, cx: &Context, decision: Decision, llm: &mut dyn Responder) {
    match decision {
        Decision::Switch { mode, .. } => s.mode = mode,
        Decision::Ask(prompt) => {
            if let (_, Ok(p)) = llm.predict(&prompt)
                && let Decision::Switch { mode, .. } = s.switcher.on_prediction(cx, &p)
            {
                s.mode = mode;
            }
        }
        Decision::WriteRules(prompt) => {
            if let (_, Ok(text)) = llm.write_rules(&prompt) {
                // An answer without rules leaves the rules as they were, as in a session.
                let _ = s.switcher.on_rules_written(cx, &text);
            }
        }
        Decision::Keep => {}
    }
}

/// What each shadow method has learned so far, by participant, task, logged method and shadow
/// method: a participant's later trials of the same condition start from it, as in a study.
pub type Carried = HashMap<(String, String, String, Method), Learning>;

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

/// Replays one log through `methods`, starting each from what it learned in the participant's
/// earlier trials of the task (`carried`, updated). Their LLM requests go to `llm`.
pub fn replay(
    path: &Path,
    text: &str,
    methods: &[Method],
    setup: &MethodSetup,
    config_dir: Option<&Path>,
    llm: &mut dyn Responder,
    carried: &mut Carried,
) -> Result<ShadowTrial, ShadowError> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = read_header::<String>(lines.next().unwrap_or_default())
        .map_err(|source| ShadowError::NotALog {
            path: path.to_path_buf(),
            source,
        })?
        .header;
    let task = Task::load(&header.task, config_dir)?;
    let layout_scene = task.scene(header.layout)?;
    let key = |m: Method| {
        (
            header.participant.clone(),
            task.name.clone(),
            header.method.clone(),
            m,
        )
    };
    let mut shadows: Vec<Shadow> = methods
        .iter()
        .map(|&m| {
            let learning = carried.get(&key(m)).cloned().unwrap_or_default();
            let setup = MethodSetup {
                subtasks: task.subtasks.clone(),
                learning,
                ..setup.clone()
            };
            method(m, &setup).map(|sw| Shadow {
                method: m,
                mode: sw.start_mode(),
                switcher: sw,
                corrections: 0,
            })
        })
        .collect::<Result<_, _>>()?;
    let mut real_mode = Mode::TRANSLATE;
    let mut real = 0;
    let mut state: Option<(Scene, ArmState)> = None;
    // Records this lams does not know (prompts, or a newer log's) are passed over.
    for record in lines.filter_map(|l| serde_json::from_str::<LogRecord>(l).ok()) {
        match record {
            LogRecord::TrialStart { mode, .. } | LogRecord::ModeChange { mode, .. } => {
                real_mode = mode
            }
            LogRecord::ManualSwitches { total, .. } => real = u64::from(total),
            LogRecord::TrialEnd { switches, .. } => real = u64::from(switches),
            LogRecord::State {
                pose,
                gripper,
                objects,
                ..
            } => {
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
                let arm = ArmState {
                    time: Duration::ZERO,
                    pose: Pose::from_kinova(pose),
                    gripper,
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
                    run_decision(s, &cx, d, llm);
                }
                state = Some((scene, arm));
            }
            LogRecord::Stick { x, y, .. } => {
                let Some(d) = pushed(x, y) else {
                    continue;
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
                    run_decision(s, &cx, decision, llm);
                }
            }
            _ => {}
        }
    }
    for s in shadows.iter_mut() {
        if let Some(l) = s.switcher.take_learning() {
            carried.insert(key(s.method), l);
        }
    }
    Ok(ShadowTrial {
        file: path.to_path_buf(),
        method: header.method.clone(),
        real,
        estimates: shadows
            .into_iter()
            .map(|s| (s.method, s.corrections))
            .collect(),
    })
}

/// The trials as a table: the logged method and its real count, then each shadow method's
/// estimate; and each method's mean over the trials.
pub fn render(trials: &[ShadowTrial]) -> String {
    let Some(first) = trials.first() else {
        return "no trials\n".into();
    };
    let names: Vec<&str> = first.estimates.iter().map(|(m, _)| m.name()).collect();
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
