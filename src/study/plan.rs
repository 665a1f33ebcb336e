//! Study planning: counterbalanced method orders (balanced Latin squares), so that every method
//! stands in every position equally often and follows every other method equally often.

use crate::session::Method;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A balanced Latin square of `n` treatments: rows are orders. For even `n`, `n` rows in which
/// every treatment follows every other exactly once; for odd `n`, `2n` rows (each order and
/// its mirror), which balances first-order carry-over too.
pub fn balanced_latin_square(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return Vec::new();
    }
    // The first row: 0, n-1, 1, n-2, 2, … (Williams)
    let mut first = Vec::with_capacity(n);
    let (mut lo, mut hi) = (0usize, n);
    for i in 0..n {
        if i % 2 == 0 {
            first.push(lo);
            lo += 1;
        } else {
            hi -= 1;
            first.push(hi);
        }
    }
    let mut rows: Vec<Vec<usize>> = (0..n)
        .map(|r| first.iter().map(|c| (c + r) % n).collect())
        .collect();
    if n % 2 == 1 {
        let mirrored: Vec<Vec<usize>> = rows
            .iter()
            .map(|r| r.iter().rev().copied().collect())
            .collect();
        rows.extend(mirrored);
    }
    rows
}

/// One participant's method order in one trial.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanRow {
    pub participant: String,
    pub trial: u32,
    pub order: Vec<Method>,
}

/// A plan file (`lams study plan --format json`) that does not read: where, and why.
#[derive(Debug, thiserror::Error)]
#[error(
    "{}:{line}:{column}: not a plan ({message}); make one with `lams study plan --format json`",
    path.display()
)]
pub struct PlanError {
    pub path: PathBuf,
    pub line: usize,
    pub column: usize,
    pub message: String,
}

/// The plan in `text`, the file at `path` (named in the error, with the mistake's line and
/// column).
pub fn read_plan(path: &Path, text: &str) -> Result<Vec<PlanRow>, PlanError> {
    serde_json::from_str(text).map_err(|e: serde_json::Error| {
        // serde_json says the place at the end of its message; it is said once, in front.
        let full = e.to_string();
        let place = format!(" at line {} column {}", e.line(), e.column());
        PlanError {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: full.strip_suffix(&place).unwrap_or(&full).to_string(),
        }
    })
}

/// Participant ids as a study writes them: P01, P02, …
pub fn participant_id(i: usize) -> String {
    format!("P{:02}", i + 1)
}

/// The plan: participant `p` in trial `t` takes row `(p + t) mod rows` of the square, so each
/// trial is counterbalanced across participants and each participant meets different orders.
pub fn plan(methods: &[Method], participants: usize, trials: u32) -> Vec<PlanRow> {
    let square = balanced_latin_square(methods.len());
    let mut out = Vec::new();
    if square.is_empty() {
        return out;
    }
    for p in 0..participants {
        for t in 0..trials {
            let row = &square[(p + t as usize) % square.len()];
            out.push(PlanRow {
                participant: participant_id(p),
                trial: t + 1,
                order: row.iter().map(|i| methods[*i]).collect(),
            });
        }
    }
    out
}

/// The plan as a plain table.
pub fn plan_table(rows: &[PlanRow], methods: usize) -> String {
    let mut s = String::from("participant  trial");
    for i in 1..=methods {
        s.push_str(&format!("  {:<16}", format!("method {i}")));
    }
    s = s.trim_end().to_string();
    s.push('\n');
    for r in rows {
        let mut line = format!("{:<11}  {:>5}", r.participant, r.trial);
        for m in &r.order {
            line.push_str(&format!("  {:<16}", m.name()));
        }
        s.push_str(line.trim_end());
        s.push('\n');
    }
    s
}

/// The plan as CSV: `participant,trial,position,method`.
pub fn plan_csv(rows: &[PlanRow]) -> String {
    let mut s = String::from("participant,trial,position,method\n");
    for r in rows {
        for (i, m) in r.order.iter().enumerate() {
            s.push_str(&format!("{},{},{},{}\n", r.participant, r.trial, i + 1, m));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_latin(rows: &[Vec<usize>], n: usize) -> bool {
        rows.iter().all(|r| {
            let mut s = r.clone();
            s.sort();
            s == (0..n).collect::<Vec<_>>()
        }) && (0..n).all(|col| {
            let mut counts = vec![0; n];
            rows.iter().for_each(|r| counts[r[col]] += 1);
            counts.iter().all(|c| *c == rows.len() / n)
        })
    }

    /// How often `b` directly follows `a`, over all rows.
    fn follows(rows: &[Vec<usize>], a: usize, b: usize) -> usize {
        rows.iter()
            .map(|r| r.windows(2).filter(|w| w[0] == a && w[1] == b).count())
            .sum()
    }

    #[test]
    fn squares_are_latin_and_balanced_for_carry_over() {
        for n in 1..=7 {
            let rows = balanced_latin_square(n);
            assert_eq!(rows.len(), if n % 2 == 0 { n } else { 2 * n });
            assert!(is_latin(&rows, n), "n = {n}: {rows:?}");
            let want = if n % 2 == 0 { 1 } else { 2 };
            for a in 0..n {
                for b in 0..n {
                    if a != b && n > 1 {
                        assert_eq!(follows(&rows, a, b), want, "n = {n}, {a} then {b}");
                    }
                }
            }
        }
        assert_eq!(balanced_latin_square(4)[0], vec![0, 3, 1, 2]);
    }

    #[test]
    fn a_plan_file_reads_back_and_one_cut_short_is_named_with_its_place() {
        let rows = plan(&[Method::Lams, Method::Grouped], 2, 1);
        let text = serde_json::to_string_pretty(&rows).unwrap();
        let path = Path::new("/study/plan.json");
        assert_eq!(read_plan(path, &text).unwrap(), rows);
        let cut = &text[..text.len() - 20];
        let e = read_plan(path, cut).unwrap_err();
        // The end of the file, where the plan stops short.
        assert_eq!((e.line, e.path.as_path()), (cut.lines().count(), path));
        let shown = e.to_string();
        assert!(
            shown.starts_with(&format!("/study/plan.json:{}:", e.line))
                && shown.contains("EOF while parsing")
                && !shown.contains(" at line "),
            "{shown}"
        );
    }

    #[test]
    fn every_method_appears_once_per_position_across_participants_in_each_trial() {
        let methods = [
            Method::Lams,
            Method::StaticLlm,
            Method::Heuristic,
            Method::Grouped,
        ];
        let rows = plan(&methods, 8, 3);
        assert_eq!(rows.len(), 24);
        for trial in 1..=3 {
            let in_trial: Vec<&PlanRow> = rows.iter().filter(|r| r.trial == trial).collect();
            for pos in 0..4 {
                for m in &methods {
                    let n = in_trial.iter().filter(|r| &r.order[pos] == m).count();
                    assert_eq!(n, 2, "trial {trial}, position {pos}, {m}");
                }
            }
        }
        assert_eq!(rows[0].participant, "P01");
        let csv = plan_csv(&rows);
        assert_eq!(csv.lines().count(), 1 + 24 * 4);
        assert!(plan_table(&rows, 4).starts_with("participant  trial  method 1"));
    }
}
