//! `lams shadow`: other methods' manual switches on logged trials. A method the trial ran live
//! beside the participant's (`lams run --shadow`, the paper's shadow mode) is counted from its
//! `shadow-correction` records, with no new LLM call: the study's own calls are the faithful
//! ones, as a model behind an API may have changed since. Any other method is replayed offline:
//! at each prediction point (a `state` record, after its `trigger`) it decides on the logged
//! state; the participant's next movements show the action they really used in each direction,
//! and wherever the method's mode lacks it a correction is counted — and fed to the method's
//! own learning, as the user's correction would have been. Both count as the live session does,
//! through `session::shadow`.

use crate::arm::ArmState;
use crate::core::learning::Learning;
use crate::core::scene::{Scene, SceneObject};
use crate::core::task::{Task, TaskError};
use crate::core::{Mode, Pose, Twist};
use crate::session::methods::{Method, MethodError, MethodSetup, Trigger, method};
use crate::session::record::{HeaderError, LogHeader, LogRecord, read_header};
use crate::session::shadow::{Call, Moment, Shadow, used};
use crate::sim::lockstep::Responder;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One method's count on one trial, and where it comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Estimate {
    pub method: Method,
    pub corrections: u32,
    /// From the trial's own live shadow records (else replayed offline).
    pub live: bool,
}

/// One trial: the real count and each shadow method's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadowTrial {
    pub file: PathBuf,
    /// The logged method, as the log names it.
    pub method: String,
    pub real: u64,
    pub estimates: Vec<Estimate>,
    /// Shadow records that could not be read (a torn line, or a method this lams does not
    /// know): the live counts may be short by these.
    pub unreadable: usize,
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

/// What each shadow method has learned so far, by participant, task, logged method and shadow
/// method: a participant's later trials of the same condition start from it, as in a study.
pub type Carried = HashMap<(String, String, String, Method), Learning>;

/// The methods a log ran live as shadows (its `shadow-start` records), in their order.
pub fn live_methods(text: &str) -> Vec<Method> {
    let mut methods = Vec::new();
    // Cheap test first: a log has thousands of lines and few shadow starts.
    for line in text.lines().filter(|l| l.contains("\"shadow-start\"")) {
        if let Ok(LogRecord::ShadowStart { method, .. }) = serde_json::from_str(line)
            && !methods.contains(&method)
        {
            methods.push(method);
        }
    }
    methods
}

/// How logs are replayed: through which methods, from what, and whether live records count.
pub struct Replay<'a> {
    pub methods: &'a [Method],
    pub setup: &'a MethodSetup,
    /// Where tasks may be overridden.
    pub config_dir: Option<&'a Path>,
    /// Replay every method offline, also one the log ran live (`--replay`).
    pub offline_only: bool,
}

/// Performs a shadow method's call at once: answered by `llm` (a failed one keeps the mode, and
/// an answer without rules keeps the rules, as in a session). What a method decides on an
/// answer may ask for one call more; a few at most, so a method that keeps asking cannot loop.
fn perform(s: &mut Shadow, at: &Moment, call: Call, llm: &mut dyn Responder) {
    let mut next = Some(call);
    for _ in 0..4 {
        let Some(call) = next.take() else {
            break;
        };
        next = match call {
            Call::Mode(prompt) => match llm.predict(&prompt) {
                (_, Ok(p)) => {
                    let decision = s.on_prediction(at, &p);
                    s.take(decision)
                }
                (_, Err(_)) => None,
            },
            Call::Rules(prompt) => {
                if let (_, Ok(text)) = llm.write_rules(&prompt) {
                    let _ = s.on_rules_written(at, &text);
                }
                None
            }
        };
    }
}

impl Replay<'_> {
    /// One log: the methods it ran live counted from their records, the others replayed,
    /// each starting from what it learned in the participant's earlier trials of the task
    /// (`carried`, updated). Their LLM requests go to `llm`.
    pub fn trial(
        &self,
        path: &Path,
        text: &str,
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
        // Records this lams does not know (prompts, or a newer log's) are passed over; shadow
        // records among them are counted, as the live counts may be short by them.
        let mut unreadable = 0;
        let records: Vec<LogRecord> = lines
            .filter_map(|l| {
                let record = serde_json::from_str::<LogRecord>(l).ok();
                unreadable += usize::from(record.is_none() && l.contains("\"event\":\"shadow-"));
                record
            })
            .collect();
        let live = if self.offline_only {
            Vec::new()
        } else {
            live_methods(text)
        };
        let offline: Vec<Method> = self
            .methods
            .iter()
            .copied()
            .filter(|m| !live.contains(m))
            .collect();
        let replayed = if offline.is_empty() {
            HashMap::new()
        } else {
            self.replay(&header, &records, &offline, llm, carried)?
        };
        let mut real = 0;
        let mut counted: HashMap<Method, u32> = HashMap::new();
        for record in &records {
            match record {
                LogRecord::ManualSwitches { total, .. } => real = u64::from(*total),
                LogRecord::TrialEnd { switches, .. } => real = u64::from(*switches),
                LogRecord::ShadowCorrection { method, .. } => {
                    *counted.entry(*method).or_default() += 1
                }
                _ => {}
            }
        }
        let estimates = self
            .methods
            .iter()
            .map(|&m| {
                let live = live.contains(&m);
                let source = if live { &counted } else { &replayed };
                Estimate {
                    method: m,
                    corrections: source.get(&m).copied().unwrap_or(0),
                    live,
                }
            })
            .collect();
        Ok(ShadowTrial {
            file: path.to_path_buf(),
            method: header.method.clone(),
            real,
            estimates,
            unreadable,
        })
    }

    /// Replays `records` through `methods` offline; returns each method's corrections.
    fn replay(
        &self,
        header: &LogHeader<String>,
        records: &[LogRecord],
        methods: &[Method],
        llm: &mut dyn Responder,
        carried: &mut Carried,
    ) -> Result<HashMap<Method, u32>, ShadowError> {
        let mut task = Task::load(&header.task, self.config_dir)?;
        // A drawn layout is drawn again, the same from the same seed and box.
        let layout = match header.drawn {
            Some(d) => task.push_random_layout(d.seed, &d.bounds_cm)?,
            None => header.layout,
        };
        let layout_scene = task.scene(layout)?;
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
                let setup = MethodSetup {
                    subtasks: task.subtasks.clone(),
                    learning: carried.get(&key(m)).cloned().unwrap_or_default(),
                    ..self.setup.clone()
                };
                method(m, &setup).map(Shadow::new)
            })
            .collect::<Result<_, _>>()?;
        let mut real_mode = Mode::TRANSLATE;
        // A log older than trigger records asked at pauses.
        let mut trigger = Trigger::Pause;
        let mut state: Option<(Duration, Scene, ArmState)> = None;
        for record in records {
            match record {
                LogRecord::TrialStart { mode, .. } | LogRecord::ModeChange { mode, .. } => {
                    real_mode = *mode
                }
                LogRecord::Trigger { trigger: t, .. } => trigger = t.clone(),
                LogRecord::State {
                    at_ms,
                    pose,
                    gripper,
                    objects,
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
                        pose: Pose::from_kinova(*pose),
                        gripper: *gripper,
                        twist: Twist::ZERO,
                        faults: vec![],
                    };
                    let at = Moment {
                        now: Duration::from_millis(*at_ms),
                        task: &task,
                        scene: &scene,
                        arm: Some(&arm),
                    };
                    for s in shadows.iter_mut() {
                        let decision = s.on_trigger(&at, &trigger);
                        if let Some(call) = s.take(decision) {
                            perform(s, &at, call, llm);
                        }
                    }
                    state = Some((at.now, scene, arm));
                }
                LogRecord::Stick { x, y, at_ms, .. } => {
                    let Some((direction, action)) = used(&real_mode, *x, *y) else {
                        continue;
                    };
                    let Some((_, scene, arm)) = state.as_ref() else {
                        continue;
                    };
                    let at = Moment {
                        now: Duration::from_millis(*at_ms),
                        task: &task,
                        scene,
                        arm: Some(arm),
                    };
                    for s in shadows.iter_mut() {
                        if let Some((_, Some(call))) = s.on_movement(&at, direction, action) {
                            perform(s, &at, call, llm);
                        }
                    }
                }
                _ => {}
            }
        }
        let mut counts = HashMap::new();
        for s in shadows.iter_mut() {
            if let Some(l) = s.take_learning() {
                carried.insert(key(s.method()), l);
            }
            counts.insert(s.method(), s.corrections());
        }
        Ok(counts)
    }
}

/// The trials as a table: the logged method and its real count, then each shadow method's
/// estimate, and whether the row's estimates are the trial's own live counts or replayed;
/// and each method's mean over the trials.
pub fn render(trials: &[ShadowTrial]) -> String {
    let Some(first) = trials.first() else {
        return "no trials\n".into();
    };
    let names: Vec<&str> = first.estimates.iter().map(|e| e.method.name()).collect();
    let mut s = format!(
        "| log | method | real |{} shadow |\n|---|---|---:|",
        names.iter().map(|n| format!(" {n} |")).collect::<String>()
    );
    s.push_str(&"---:|".repeat(names.len()));
    s.push_str("---|\n");
    for t in trials {
        let file = t
            .file
            .file_name()
            .map_or(String::new(), |f| f.to_string_lossy().into_owned());
        s.push_str(&format!("| {file} | {} | {} |", t.method, t.real));
        for e in &t.estimates {
            s.push_str(&format!(" {} |", e.corrections));
        }
        s.push_str(&format!(" {} |\n", sources(&t.estimates)));
    }
    let n = trials.len() as f64;
    let real: f64 = trials.iter().map(|t| t.real as f64).sum::<f64>() / n;
    s.push_str(&format!("| mean of {} | | {real:.2} |", trials.len()));
    for i in 0..names.len() {
        let m: f64 = trials
            .iter()
            .filter_map(|t| t.estimates.get(i))
            .map(|e| e.corrections as f64)
            .sum::<f64>()
            / n;
        s.push_str(&format!(" {m:.2} |"));
    }
    s.push_str(" |\n");
    s
}

/// "live", "replayed", or which are which when a row has both.
fn sources(estimates: &[Estimate]) -> String {
    let names = |live: bool| {
        estimates
            .iter()
            .filter(|e| e.live == live)
            .map(|e| e.method.name())
            .collect::<Vec<_>>()
    };
    match (names(true), names(false)) {
        (l, r) if r.is_empty() && !l.is_empty() => "live".into(),
        (l, _) if l.is_empty() => "replayed".into(),
        (l, r) => format!("live: {}; replayed: {}", l.join(", "), r.join(", ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(method: Method, corrections: u32, live: bool) -> Estimate {
        Estimate {
            method,
            corrections,
            live,
        }
    }

    #[test]
    fn the_table_says_which_estimates_are_live_and_which_replayed() {
        let trial = |name: &str, estimates| ShadowTrial {
            file: PathBuf::from(format!("/logs/{name}")),
            method: "lams".into(),
            real: 4,
            estimates,
            unreadable: 0,
        };
        let table = render(&[
            trial(
                "a.jsonl",
                vec![
                    estimate(Method::NumState, 3, true),
                    estimate(Method::Memory, 1, true),
                ],
            ),
            trial(
                "b.jsonl",
                vec![
                    estimate(Method::NumState, 5, true),
                    estimate(Method::Memory, 2, false),
                ],
            ),
            trial(
                "c.jsonl",
                vec![
                    estimate(Method::NumState, 0, false),
                    estimate(Method::Memory, 0, false),
                ],
            ),
        ]);
        assert_eq!(
            table,
            "| log | method | real | num-state | memory | shadow |\n\
             |---|---|---:|---:|---:|---|\n\
             | a.jsonl | lams | 4 | 3 | 1 | live |\n\
             | b.jsonl | lams | 4 | 5 | 2 | live: num-state; replayed: memory |\n\
             | c.jsonl | lams | 4 | 0 | 0 | replayed |\n\
             | mean of 3 | | 4.00 | 2.67 | 1.00 | |\n"
        );
    }

    #[test]
    fn a_live_count_is_its_correction_records_and_a_torn_one_is_told() {
        let text = concat!(
            r#"{"event":"log-start","schema":1,"participant":"P01","task":"water-pouring","layout":0,"trial":1,"method":"lams","started":"x","lams_version":"0.1.0"}"#,
            "\n",
            r#"{"event":"shadow-start","at_ms":0,"method":"num-state","mode":["move-forward","move-backward","move-left","move-right"]}"#,
            "\n",
            r#"{"event":"shadow-correction","at_ms":5,"method":"num-state","directions":["up"],"actions":["move-up"],"total":1}"#,
            "\n",
            r#"{"event":"shadow-correction","at_ms":9,"method":"num-st"#,
            "\n",
            r#"{"event":"trial-end","at_ms":11,"switches":3,"success":true,"reason":"experimenter"}"#,
        );
        let setup = MethodSetup::default();
        let replay = Replay {
            methods: &[Method::NumState],
            setup: &setup,
            config_dir: None,
            offline_only: false,
        };
        let t = replay
            .trial(
                Path::new("t.jsonl"),
                text,
                &mut crate::sim::lockstep::Unanswered,
                &mut Carried::new(),
            )
            .unwrap();
        assert_eq!(t.real, 3);
        assert_eq!(t.estimates, vec![estimate(Method::NumState, 1, true)]);
        assert_eq!(t.unreadable, 1);
    }

    #[test]
    fn a_logs_live_methods_are_its_shadow_starts_and_a_torn_line_is_passed_over() {
        let text = concat!(
            r#"{"event":"shadow-start","at_ms":0,"method":"num-state","mode":["move-forward","move-backward","move-left","move-right"]}"#,
            "\n",
            r#"{"event":"shadow-start","at_ms":0,"method":"teleport","mode":[]}"#,
            "\n",
            r#"{"event":"shadow-start","at_ms":0,"meth"#,
            "\n",
            r#"{"event":"shadow-start","at_ms":0,"method":"top-action","mode":["move-forward","move-backward","move-left","move-right"]}"#,
        );
        assert_eq!(
            live_methods(text),
            vec![Method::NumState, Method::TopAction]
        );
        assert_eq!(live_methods(""), vec![]);
    }
}
