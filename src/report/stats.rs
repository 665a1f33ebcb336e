//! Paired statistics for the study: the Wilcoxon signed-rank test between two methods (paired
//! by participant), Holm's step-down correction, and the table of every pair per task × trial.
//!
//! Conventions: zero differences are dropped before ranking (Wilcoxon's original convention,
//! SciPy's `zero_method="wilcox"`); tied |differences| get mid-ranks. W is the smaller of the
//! two rank sums. With at most [`EXACT_MAX_N`] non-zero differences the two-sided p is exact:
//! the permutation distribution of W+ over all 2ⁿ sign patterns of the observed ranks (so it
//! stays exact with ties). Above that, the normal approximation with the tie correction of the
//! variance and no continuity correction.

use super::log::TrialRecord;
use super::table::{csv_field, method_order};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Largest number of non-zero differences for which the p value is exact.
pub const EXACT_MAX_N: usize = 25;

/// How a p value was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PMethod {
    Exact,
    Normal,
}

/// The result of a two-sided Wilcoxon signed-rank test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wilcoxon {
    /// min(W+, W−).
    pub w: f64,
    /// Sum of the ranks of the positive differences.
    pub w_plus: f64,
    /// Number of non-zero differences (pairs used).
    pub n: usize,
    /// Two-sided p; `None` when every difference is zero (no test).
    pub p: Option<f64>,
    pub method: PMethod,
}

/// Wilcoxon signed-rank test of the paired differences `d` (x − y), two-sided. Non-finite
/// differences are ignored.
pub fn wilcoxon(d: &[f64]) -> Wilcoxon {
    let mut nonzero: Vec<f64> = d
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v != 0.0)
        .collect();
    let n = nonzero.len();
    nonzero.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Mid-ranks, doubled so they are integers.
    let mut ranks2 = vec![0u64; n];
    let mut ties: Vec<usize> = Vec::new();
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && nonzero[j + 1].abs() == nonzero[i].abs() {
            j += 1;
        }
        // Ranks i+1 ..= j+1; their mean doubled is i + j + 2.
        for r in &mut ranks2[i..=j] {
            *r = (i + j + 2) as u64;
        }
        ties.push(j - i + 1);
        i = j + 1;
    }
    let w_plus2: u64 = nonzero
        .iter()
        .zip(&ranks2)
        .filter(|(v, _)| **v > 0.0)
        .map(|(_, r)| *r)
        .sum();
    let total2: u64 = ranks2.iter().sum();
    let w_plus = w_plus2 as f64 / 2.0;
    let w_minus = (total2 - w_plus2) as f64 / 2.0;
    let w = w_plus.min(w_minus);
    if n == 0 {
        return Wilcoxon {
            w,
            w_plus,
            n,
            p: None,
            method: PMethod::Exact,
        };
    }
    if n <= EXACT_MAX_N {
        // counts[s] = number of sign patterns whose doubled W+ is s.
        let mut counts = vec![0f64; total2 as usize + 1];
        counts[0] = 1.0;
        let mut reach = 0usize;
        for &r in &ranks2 {
            let r = r as usize;
            for s in (0..=reach).rev() {
                if counts[s] != 0.0 {
                    counts[s + r] += counts[s];
                }
            }
            reach += r;
        }
        let all = 2f64.powi(n as i32);
        let w_small2 = w_plus2.min(total2 - w_plus2) as usize;
        let lower: f64 = counts[..=w_small2].iter().sum();
        let p = (2.0 * lower / all).min(1.0);
        Wilcoxon {
            w,
            w_plus,
            n,
            p: Some(p),
            method: PMethod::Exact,
        }
    } else {
        let nf = n as f64;
        let mean = nf * (nf + 1.0) / 4.0;
        let tie_term: f64 = ties
            .iter()
            .map(|&t| {
                let t = t as f64;
                t * t * t - t
            })
            .sum();
        let var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie_term / 48.0;
        let p = if var > 0.0 {
            let z = (w_plus - mean) / var.sqrt();
            (erfc(z.abs() / std::f64::consts::SQRT_2)).min(1.0)
        } else {
            1.0
        };
        Wilcoxon {
            w,
            w_plus,
            n,
            p: Some(p),
            method: PMethod::Normal,
        }
    }
}

/// The complementary error function, to about 1e-13 relative: a power series below 3, a
/// continued fraction above (where the series would lose the tail).
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 3.0 {
        // erf(x) = 2/√π Σ (−1)^k x^(2k+1) / (k! (2k+1))
        let mut term = x;
        let mut sum = x;
        let x2 = x * x;
        for k in 1..200 {
            term *= -x2 / k as f64;
            let add = term / (2 * k + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        1.0 - sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        // erfc(x) = exp(−x²)/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + …)))))
        let mut f = x;
        for k in (1..60).rev() {
            f = x + (k as f64 / 2.0) / f;
        }
        (-x * x).exp() / std::f64::consts::PI.sqrt() / f
    }
}

/// Holm's step-down adjusted p values, in the order given. `None` entries (no test) are not
/// part of the family and stay `None`.
pub fn holm(p: &[Option<f64>]) -> Vec<Option<f64>> {
    let mut tested: Vec<(usize, f64)> = p
        .iter()
        .enumerate()
        .filter_map(|(i, v)| v.map(|v| (i, v)))
        .collect();
    tested.sort_by(|a, b| a.1.total_cmp(&b.1));
    let m = tested.len();
    let mut out = vec![None; p.len()];
    let mut running = 0.0f64;
    for (k, (i, v)) in tested.into_iter().enumerate() {
        let adjusted = ((m - k) as f64 * v).min(1.0);
        running = running.max(adjusted);
        out[i] = Some(running);
    }
    out
}

/// One test of the stats table.
#[derive(Debug, Clone, PartialEq)]
pub struct PairTest {
    pub task: String,
    pub trial: u64,
    pub method_a: String,
    pub method_b: String,
    /// Participants with a trial under both methods.
    pub pairs: usize,
    /// Differences are a − b in manual switches.
    pub test: Wilcoxon,
    /// Holm-adjusted across the pairs of methods of this task and trial.
    pub p_holm: Option<f64>,
}

/// Method → participant → manual switches.
type SwitchesByMethod<'a> = BTreeMap<&'a str, BTreeMap<&'a str, f64>>;

/// Wilcoxon tests of manual switches between every pair of methods, per task and trial, paired
/// by participant, Holm-corrected within each task × trial.
pub fn pairwise_tests(trials: &[TrialRecord]) -> Vec<PairTest> {
    let mut by: BTreeMap<&str, BTreeMap<u64, SwitchesByMethod>> = BTreeMap::new();
    for t in trials {
        by.entry(&t.id.task)
            .or_default()
            .entry(t.id.trial)
            .or_default()
            .entry(&t.id.method)
            .or_default()
            .insert(&t.id.participant, t.metrics.manual_switches as f64);
    }
    let mut out = Vec::new();
    for (task, per_trial) in &by {
        for (trial, per_method) in per_trial {
            let mut methods: Vec<&str> = per_method.keys().copied().collect();
            methods.sort_by(|a, b| method_order(a, b));
            let mut family = Vec::new();
            for (i, a) in methods.iter().enumerate() {
                for b in &methods[i + 1..] {
                    let xa = &per_method[a];
                    let xb = &per_method[b];
                    let d: Vec<f64> = xa
                        .iter()
                        .filter_map(|(p, va)| xb.get(p).map(|vb| va - vb))
                        .collect();
                    family.push(PairTest {
                        task: task.to_string(),
                        trial: *trial,
                        method_a: a.to_string(),
                        method_b: b.to_string(),
                        pairs: d.len(),
                        test: wilcoxon(&d),
                        p_holm: None,
                    });
                }
            }
            let p: Vec<Option<f64>> = family.iter().map(|t| t.test.p).collect();
            for (t, adj) in family.iter_mut().zip(holm(&p)) {
                t.p_holm = adj;
            }
            out.extend(family);
        }
    }
    out
}

fn p_text(p: Option<f64>) -> String {
    match p {
        None => "–".into(),
        Some(p) if p < 0.0001 => format!("{p:.2e}"),
        Some(p) => format!("{p:.4}"),
    }
}

/// Markdown table of the tests, with a note on the conventions.
pub fn render_stats_markdown(tests: &[PairTest]) -> String {
    let mut md = String::from("## Wilcoxon signed-rank tests (manual switches)\n\n");
    md.push_str(
        "Paired by participant; zero differences dropped (n counts the rest); W = min(W+, W−); \
         two-sided p, exact for n ≤ 25, else normal approximation with tie correction; \
         Holm-adjusted within each task × trial.\n\n",
    );
    md.push_str("| task | trial | A | B | pairs | n | W | W+ | p | p (Holm) | p from |\n");
    md.push_str("|---|---:|---|---|---:|---:|---:|---:|---:|---:|---|\n");
    for t in tests {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t.task.replace('|', "\\|"),
            t.trial,
            t.method_a.replace('|', "\\|"),
            t.method_b.replace('|', "\\|"),
            t.pairs,
            t.test.n,
            t.test.w,
            t.test.w_plus,
            p_text(t.test.p),
            p_text(t.p_holm),
            match (t.test.p, t.test.method) {
                (None, _) => "no non-zero difference",
                (_, PMethod::Exact) => "exact",
                (_, PMethod::Normal) => "normal",
            },
        );
    }
    md
}

/// CSV of the tests; p of a test that could not be done is empty.
pub fn render_stats_csv(tests: &[PairTest]) -> String {
    let mut csv = String::from("task,trial,method_a,method_b,pairs,n,w,w_plus,p,p_holm,p_method\n");
    for t in tests {
        let fields = [
            csv_field(&t.task),
            t.trial.to_string(),
            csv_field(&t.method_a),
            csv_field(&t.method_b),
            t.pairs.to_string(),
            t.test.n.to_string(),
            t.test.w.to_string(),
            t.test.w_plus.to_string(),
            t.test.p.map(|p| format!("{p}")).unwrap_or_default(),
            t.p_holm.map(|p| format!("{p}")).unwrap_or_default(),
            match t.test.method {
                PMethod::Exact => "exact".into(),
                PMethod::Normal => "normal".into(),
            },
        ];
        csv.push_str(&fields.join(","));
        csv.push('\n');
    }
    csv
}
