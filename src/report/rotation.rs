//! The rotation-prediction accuracy the paper reports (pitch 80 %, yaw 40 %, roll 50 %), and
//! the false gripper mappings, from the session logs.
//!
//! Definitions, per trial, summed per task × method:
//! - A **use** of an action is a movement (stick pushes between two `stop` records) in which a
//!   pushed direction carried it; one per movement, direction and action.
//! - A rotational use is **correct** when the method had mapped the action (the direction's
//!   last change before the use was the method's: `llm`, `second-choice`, `heuristic`,
//!   `memory`, or the trial's start mode), and **by hand** when the user had switched to it
//!   (`manual` or `grouped`). Required = correct + by hand; accuracy = correct / required.
//! - A **false gripper mapping** is a method's change that put open or close gripper on a
//!   direction which the user then changed by hand before using it.

use super::log::TrialRecord;
use super::table::{csv_field, method_order};
use serde_json::Value;
use std::fmt::Write as _;

/// The three rotations, in the paper's order.
pub const ROTATIONS: [&str; 3] = ["pitch", "yaw", "roll"];

/// Counts of one trial or of a task × method.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RotationCounts {
    /// Per rotation (ROTATIONS order): uses the method had mapped.
    pub correct: [u64; 3],
    /// Per rotation: uses the user had switched to by hand.
    pub by_hand: [u64; 3],
    /// The method's gripper mappings, and the false ones among them.
    pub gripper_mapped: u64,
    pub gripper_false: u64,
}

impl RotationCounts {
    pub fn required(&self, r: usize) -> u64 {
        self.correct[r] + self.by_hand[r]
    }

    pub fn accuracy(&self, r: usize) -> Option<f64> {
        let n = self.required(r);
        (n > 0).then(|| self.correct[r] as f64 / n as f64)
    }

    fn add(&mut self, o: &RotationCounts) {
        for r in 0..3 {
            self.correct[r] += o.correct[r];
            self.by_hand[r] += o.by_hand[r];
        }
        self.gripper_mapped += o.gripper_mapped;
        self.gripper_false += o.gripper_false;
    }
}

fn rotation_of(action: &str) -> Option<usize> {
    ROTATIONS.iter().position(|r| action.starts_with(r))
}

fn is_gripper(action: &str) -> bool {
    action.ends_with("-gripper")
}

fn by_user(initiator: &str) -> bool {
    matches!(initiator, "manual" | "grouped")
}

/// Per direction (up, down, left, right): the action and whether the method set it.
type Mapping = [(Option<String>, bool); 4];

fn mapping_of(mode: &Value, auto: bool) -> Option<Mapping> {
    let a = mode.as_array()?;
    if a.len() != 4 {
        return None;
    }
    Some(std::array::from_fn(|i| {
        (a[i].as_str().map(str::to_string), auto)
    }))
}

/// The counts of one log's text. Lines that do not parse are passed over (the report warns
/// about them already).
pub fn count_log(text: &str) -> RotationCounts {
    let mut c = RotationCounts::default();
    let mut mapping: Option<Mapping> = None;
    // Directions whose method-set gripper action has not been used yet.
    let mut gripper_pending = [false; 4];
    let mut used: Vec<(usize, String)> = Vec::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        match v["event"].as_str() {
            Some("trial-start") => mapping = mapping_of(&v["mode"], true),
            Some("mode-change") => {
                let auto = !by_user(v["initiator"].as_str().unwrap_or("manual"));
                let (Some(new), Some(map)) = (mapping_of(&v["mode"], auto), mapping.as_mut())
                else {
                    continue;
                };
                let changed: Vec<usize> = v["directions"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|d| {
                        ["up", "down", "left", "right"]
                            .iter()
                            .position(|n| Some(*n) == d.as_str())
                    })
                    .collect();
                for d in changed {
                    if !auto && gripper_pending[d] {
                        c.gripper_false += 1;
                    }
                    gripper_pending[d] = false;
                    if auto && new[d].0.as_deref().is_some_and(is_gripper) {
                        c.gripper_mapped += 1;
                        gripper_pending[d] = true;
                    }
                    map[d] = new[d].clone();
                }
            }
            Some("stop") => used.clear(),
            Some("stick") => {
                let (x, y) = (
                    v["x"].as_f64().unwrap_or(0.0),
                    v["y"].as_f64().unwrap_or(0.0),
                );
                let Some(map) = mapping.as_ref() else {
                    continue;
                };
                let pushed = [y > 0.0, y < 0.0, x < 0.0, x > 0.0];
                for d in (0..4).filter(|d| pushed[*d]) {
                    let (Some(action), auto) = &map[d] else {
                        continue;
                    };
                    gripper_pending[d] = false;
                    if used.iter().any(|(u, a)| *u == d && a == action) {
                        continue;
                    }
                    used.push((d, action.clone()));
                    if let Some(r) = rotation_of(action) {
                        if *auto {
                            c.correct[r] += 1;
                        } else {
                            c.by_hand[r] += 1;
                        }
                    }
                }
            }
            _ => {}
        }
    }
    c
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationRow {
    pub task: String,
    pub method: String,
    pub trials: usize,
    pub counts: RotationCounts,
}

/// Sums the trials' counts per task × method (table order). `count` gives a trial's counts
/// (reading its log).
pub fn aggregate(
    trials: &[TrialRecord],
    mut count: impl FnMut(&TrialRecord) -> Option<RotationCounts>,
) -> Vec<RotationRow> {
    let mut rows: Vec<RotationRow> = Vec::new();
    for t in trials {
        let Some(c) = count(t) else { continue };
        match rows
            .iter_mut()
            .find(|r| r.task == t.id.task && r.method == t.id.method)
        {
            Some(r) => {
                r.trials += 1;
                r.counts.add(&c);
            }
            None => rows.push(RotationRow {
                task: t.id.task.clone(),
                method: t.id.method.clone(),
                trials: 1,
                counts: c,
            }),
        }
    }
    rows.sort_by(|a, b| {
        a.task
            .cmp(&b.task)
            .then_with(|| method_order(&a.method, &b.method))
    });
    rows
}

fn cell(c: &RotationCounts, r: usize) -> String {
    match c.accuracy(r) {
        Some(a) => format!("{:.0} % ({}/{})", a * 100.0, c.correct[r], c.required(r)),
        None => "–".into(),
    }
}

pub fn render_markdown(rows: &[RotationRow]) -> String {
    let mut out = String::from(
        "## Rotation predictions\n\nCorrect / required uses of each rotation (required: the method had mapped it, or the user switched to it by hand); false gripper mappings: the method's gripper mappings the user changed before using them.\n\n| task | method | trials | pitch | yaw | roll | false gripper |\n|---|---|---:|---:|---:|---:|---:|\n",
    );
    for row in rows {
        let c = &row.counts;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} of {} |",
            row.task,
            row.method,
            row.trials,
            cell(c, 0),
            cell(c, 1),
            cell(c, 2),
            c.gripper_false,
            c.gripper_mapped
        );
    }
    out
}

pub fn render_csv(rows: &[RotationRow]) -> String {
    let mut out = String::from(
        "task,method,trials,rotation,correct,by_hand,required,accuracy,gripper_mapped,gripper_false\n",
    );
    for row in rows {
        let c = &row.counts;
        for (r, name) in ROTATIONS.iter().enumerate() {
            let _ = writeln!(
                out,
                "{},{},{},{name},{},{},{},{},{},{}",
                csv_field(&row.task),
                csv_field(&row.method),
                row.trials,
                c.correct[r],
                c.by_hand[r],
                c.required(r),
                c.accuracy(r).map(|a| format!("{a:.4}")).unwrap_or_default(),
                c.gripper_mapped,
                c.gripper_false
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const START: &str = r#"{"event":"trial-start","at_ms":0,"task":"t","layout":0,"trial":1,"method":"lams","mode":["move-forward","move-backward","move-left","move-right"]}"#;

    fn change(dirs: &str, mode: &str, initiator: &str) -> String {
        format!(
            r#"{{"event":"mode-change","at_ms":1,"directions":[{dirs}],"mode":[{mode}],"initiator":"{initiator}"}}"#
        )
    }

    fn stick(x: f64, y: f64) -> String {
        format!(r#"{{"event":"stick","at_ms":2,"x":{x},"y":{y}}}"#)
    }

    const STOP: &str = r#"{"event":"stop","at_ms":3,"reason":"neutral"}"#;

    #[test]
    fn a_mapped_rotation_used_is_correct_and_a_hand_switched_one_is_required() {
        let log = [
            START.to_string(),
            // The LLM maps pitch up; the user uses it twice in one movement, then again.
            change(
                r#""up""#,
                r#""pitch-up","move-backward","move-left","move-right""#,
                "llm",
            ),
            stick(0.0, 0.9),
            stick(0.0, 0.8),
            STOP.into(),
            stick(0.0, 0.5),
            STOP.into(),
            // The user switches left to yaw by hand and uses it.
            change(
                r#""left""#,
                r#""pitch-up","move-backward","yaw-left","move-right""#,
                "manual",
            ),
            stick(-0.7, 0.0),
            STOP.into(),
            // The LLM maps close gripper on down; the user changes it before using it.
            change(
                r#""down""#,
                r#""pitch-up","close-gripper","yaw-left","move-right""#,
                "second-choice",
            ),
            change(
                r#""down""#,
                r#""pitch-up","move-down","yaw-left","move-right""#,
                "manual",
            ),
            "{torn".into(),
        ]
        .join("\n");
        let c = count_log(&log);
        assert_eq!(
            c.correct,
            [2, 0, 0],
            "pitch mapped and used in two movements"
        );
        assert_eq!(c.by_hand, [0, 1, 0], "yaw switched to by hand");
        assert_eq!(c.accuracy(0), Some(1.0));
        assert_eq!(c.accuracy(1), Some(0.0));
        assert_eq!(c.accuracy(2), None);
        assert_eq!((c.gripper_mapped, c.gripper_false), (1, 1));
        let rows = vec![RotationRow {
            task: "t".into(),
            method: "lams".into(),
            trials: 1,
            counts: c,
        }];
        let md = render_markdown(&rows);
        assert!(
            md.contains("| t | lams | 1 | 100 % (2/2) | 0 % (0/1) | – | 1 of 1 |"),
            "{md}"
        );
        assert!(render_csv(&rows).contains("t,lams,1,yaw,0,1,1,0.0000,1,1"));
    }

    #[test]
    fn a_used_gripper_mapping_is_not_false() {
        let log = [
            START.to_string(),
            change(
                r#""down""#,
                r#""move-forward","close-gripper","move-left","move-right""#,
                "llm",
            ),
            stick(0.0, -1.0),
            STOP.into(),
            change(
                r#""down""#,
                r#""move-forward","move-down","move-left","move-right""#,
                "manual",
            ),
        ]
        .join("\n");
        let c = count_log(&log);
        assert_eq!((c.gripper_mapped, c.gripper_false), (1, 0));
    }
}
