//! The study's table: trials grouped by task × method × trial with mean, sd and n of each
//! metric, and its Markdown and CSV renderings (plus a CSV of every trial).

use super::log::TrialRecord;
use std::cmp::Ordering;
use std::fmt::Write as _;

/// Mean, sample standard deviation (n − 1; `None` below two values) and count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub mean: f64,
    pub sd: Option<f64>,
    pub n: usize,
}

impl Summary {
    /// `None` for no values.
    pub fn of(values: &[f64]) -> Option<Summary> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = (n > 1).then(|| {
            let ss: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
            (ss / (n - 1) as f64).sqrt()
        });
        Some(Summary { mean, sd, n })
    }
}

/// One row of the table: the trials of one task, method and trial number.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRow {
    pub task: String,
    pub method: String,
    pub trial: u64,
    /// Participants, in the order of `manual_switches`' values.
    pub participants: Vec<String>,
    pub manual_switches: Summary,
    /// Seconds.
    pub task_time_s: Summary,
    /// Trials whose task was not completed.
    pub not_completed: usize,
    /// Seconds.
    pub switching_s: Summary,
    pub llm_calls: Summary,
    pub tokens: Summary,
}

/// The aggregated study, rows sorted by task, method (in the paper's order) and trial.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StudyTable {
    pub rows: Vec<StudyRow>,
}

/// The paper's methods first, in the order it reports them; others alphabetically after.
const METHOD_ORDER: &[&str] = &[
    "lams",
    "static-llm",
    "heuristic",
    "grouped",
    "top-action",
    "num-state",
    "direct-examples",
    "memory",
    "manual",
];

/// Orders method names as the report shows them.
pub fn method_order(a: &str, b: &str) -> Ordering {
    let rank = |m: &str| {
        METHOD_ORDER
            .iter()
            .position(|k| *k == m)
            .unwrap_or(usize::MAX)
    };
    rank(a).cmp(&rank(b)).then_with(|| a.cmp(b))
}

impl StudyTable {
    /// Groups `trials` (one record per participant, task, method and trial number; the caller
    /// removes duplicates).
    pub fn aggregate(trials: &[TrialRecord]) -> StudyTable {
        let sorted = in_table_order(trials);
        let mut rows = Vec::new();
        for group in sorted.chunk_by(|a, b| {
            a.id.task == b.id.task && a.id.method == b.id.method && a.id.trial == b.id.trial
        }) {
            let first = &group[0].id;
            let values = |f: &dyn Fn(&TrialRecord) -> f64| -> Summary {
                let v: Vec<f64> = group.iter().map(|t| f(t)).collect();
                Summary::of(&v).unwrap_or(Summary {
                    mean: 0.0,
                    sd: None,
                    n: 0,
                })
            };
            rows.push(StudyRow {
                task: first.task.clone(),
                method: first.method.clone(),
                trial: first.trial,
                participants: group.iter().map(|t| t.id.participant.clone()).collect(),
                manual_switches: values(&|t| t.metrics.manual_switches as f64),
                task_time_s: values(&|t| t.metrics.task_time_ms as f64 / 1000.0),
                not_completed: group.iter().filter(|t| !t.metrics.completed).count(),
                switching_s: values(&|t| t.metrics.switching_ms as f64 / 1000.0),
                llm_calls: values(&|t| t.metrics.llm_calls as f64),
                tokens: values(&|t| t.metrics.tokens as f64),
            });
        }
        StudyTable { rows }
    }

    /// Tasks in table order.
    pub fn tasks(&self) -> Vec<&str> {
        let mut tasks: Vec<&str> = self.rows.iter().map(|r| r.task.as_str()).collect();
        tasks.dedup();
        tasks
    }

    /// Methods in table order.
    pub fn methods(&self) -> Vec<&str> {
        let mut methods: Vec<&str> = self.rows.iter().map(|r| r.method.as_str()).collect();
        methods.sort_by(|a, b| method_order(a, b));
        methods.dedup();
        methods
    }

    /// Trial numbers present for `task`, ascending.
    pub fn trials(&self, task: &str) -> Vec<u64> {
        let mut trials: Vec<u64> = self
            .rows
            .iter()
            .filter(|r| r.task == task)
            .map(|r| r.trial)
            .collect();
        trials.sort_unstable();
        trials.dedup();
        trials
    }

    pub fn row(&self, task: &str, method: &str, trial: u64) -> Option<&StudyRow> {
        self.rows
            .iter()
            .find(|r| r.task == task && r.method == method && r.trial == trial)
    }
}

fn fixed(value: f64, places: usize) -> String {
    format!("{value:.places$}")
}

fn mean_sd(s: &Summary, places: usize) -> String {
    match s.sd {
        Some(sd) => format!("{} ± {}", fixed(s.mean, places), fixed(sd, places)),
        None => fixed(s.mean, places),
    }
}

/// Markdown: manual switches per task and method with one column per trial (as the paper
/// shows them), then every metric per task × method × trial.
pub fn render_markdown(table: &StudyTable) -> String {
    let mut md = String::new();
    md.push_str("## Manual switches (mean ± sd, n)\n\n");
    for task in table.tasks() {
        let trials = table.trials(task);
        let _ = write!(md, "| task | method |");
        for t in &trials {
            let _ = write!(md, " trial {t} |");
        }
        md.push_str("\n|---|---|");
        for _ in &trials {
            md.push_str("---:|");
        }
        md.push('\n');
        for method in table.methods() {
            if !table
                .rows
                .iter()
                .any(|r| r.task == task && r.method == method)
            {
                continue;
            }
            let _ = write!(md, "| {} | {} |", escape_md(task), escape_md(method));
            for t in &trials {
                match table.row(task, method, *t) {
                    Some(r) => {
                        let s = &r.manual_switches;
                        let _ = write!(md, " {} ({}) |", mean_sd(s, 2), s.n);
                    }
                    None => md.push_str(" – |"),
                }
            }
            md.push('\n');
        }
        md.push('\n');
    }
    md.push_str("## All metrics (mean ± sd)\n\n");
    md.push_str(
        "| task | method | trial | n | manual switches | task time (s) | not completed \
         | time switching (s) | LLM calls | tokens |\n",
    );
    md.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &table.rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            escape_md(&r.task),
            escape_md(&r.method),
            r.trial,
            r.manual_switches.n,
            mean_sd(&r.manual_switches, 2),
            mean_sd(&r.task_time_s, 1),
            r.not_completed,
            mean_sd(&r.switching_s, 1),
            mean_sd(&r.llm_calls, 1),
            mean_sd(&r.tokens, 0),
        );
    }
    md
}

/// Markdown: the same study run under several settings (profiles), side by side: per task,
/// a row per method and trial, a column per run with its manual switches (mean ± sd, n) and
/// how many trials were not completed.
pub fn render_comparison<'a>(runs: &[(&str, &'a StudyTable)]) -> String {
    let mut md = String::from("## Manual switches by profile (mean ± sd, n; not completed)\n\n");
    // Each name once, in the order the runs first name it.
    let union = |names: &dyn Fn(&'a StudyTable) -> Vec<&'a str>| {
        let mut all: Vec<&str> = Vec::new();
        for name in runs.iter().flat_map(|(_, t)| names(t)) {
            if !all.contains(&name) {
                all.push(name);
            }
        }
        all
    };
    let tasks = union(&|t| t.tasks());
    let mut methods = union(&|t| t.methods());
    methods.sort_by(|a, b| method_order(a, b));
    for task in tasks {
        let _ = write!(md, "| task | method | trial |");
        for (name, _) in runs {
            let _ = write!(md, " {} |", escape_md(name));
        }
        md.push_str("\n|---|---|---:|");
        for _ in runs {
            md.push_str("---:|");
        }
        md.push('\n');
        let mut trials: Vec<u64> = runs.iter().flat_map(|(_, t)| t.trials(task)).collect();
        trials.sort_unstable();
        trials.dedup();
        for method in &methods {
            for trial in &trials {
                let cells: Vec<Option<&StudyRow>> = runs
                    .iter()
                    .map(|(_, t)| t.row(task, method, *trial))
                    .collect();
                if cells.iter().all(Option::is_none) {
                    continue;
                }
                let _ = write!(
                    md,
                    "| {} | {} | {trial} |",
                    escape_md(task),
                    escape_md(method)
                );
                for cell in cells {
                    match cell {
                        Some(r) => {
                            let s = &r.manual_switches;
                            let _ =
                                write!(md, " {} ({}; {}) |", mean_sd(s, 2), s.n, r.not_completed);
                        }
                        None => md.push_str(" – |"),
                    }
                }
                md.push('\n');
            }
        }
        md.push('\n');
    }
    md
}

/// The published study's mean manual switches (10 participants; trial-3 values other than
/// LAMS' read from the paper's figure): task, method, trial, mean.
pub const PUBLISHED: [(&str, &str, u64, f64); 12] = [
    ("water-pouring", "lams", 1, 7.5),
    ("water-pouring", "lams", 3, 3.9),
    ("water-pouring", "static-llm", 1, 8.6),
    ("water-pouring", "static-llm", 3, 7.1),
    ("water-pouring", "heuristic", 3, 7.8),
    ("water-pouring", "grouped", 3, 13.3),
    ("book-storage", "lams", 1, 6.3),
    ("book-storage", "lams", 3, 3.3),
    ("book-storage", "static-llm", 1, 9.1),
    ("book-storage", "static-llm", 3, 8.3),
    ("book-storage", "heuristic", 3, 7.0),
    ("book-storage", "grouped", 3, 9.1),
];

/// Markdown: the table's manual switches beside the published study's, where the paper gives
/// them, with their ratio; methods the paper does not report (Manual) are listed with their
/// simulated value alone. Empty when the table has none of these rows.
pub fn render_published(table: &StudyTable) -> String {
    let mut rows = String::new();
    for (task, method, trial, published) in PUBLISHED {
        if let Some(r) = table.row(task, method, trial) {
            let s = &r.manual_switches;
            let _ = writeln!(
                rows,
                "| {task} | {method} | {trial} | {} ({}) | {} | {:.2} |",
                mean_sd(s, 2),
                s.n,
                fixed(published, 1),
                s.mean / published
            );
        }
    }
    for r in table.rows.iter().filter(|r| r.method == "manual") {
        let s = &r.manual_switches;
        let _ = writeln!(
            rows,
            "| {} | manual | {} | {} ({}) | – | – |",
            escape_md(&r.task),
            r.trial,
            mean_sd(s, 2),
            s.n
        );
    }
    if rows.is_empty() {
        return String::new();
    }
    format!(
        "## Beside the published study (mean manual switches)\n\n| task | method | trial | here (mean ± sd, n) | published | ratio |\n|---|---|---:|---:|---:|---:|\n{rows}\n"
    )
}

fn escape_md(text: &str) -> String {
    text.replace('|', "\\|")
}

/// A CSV field, quoted when it needs to be.
pub(crate) fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

fn csv_number(value: f64) -> String {
    // Short and exact enough to read back; no trailing zeros for whole numbers.
    let s = format!("{value:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

fn csv_sd(s: &Summary) -> String {
    s.sd.map(csv_number).unwrap_or_default()
}

/// The header of [`render_csv`].
pub const CSV_HEADER: &str = "task,method,trial,n,manual_switches_mean,manual_switches_sd,\
task_time_s_mean,task_time_s_sd,not_completed,switching_s_mean,switching_s_sd,\
llm_calls_mean,llm_calls_sd,tokens_mean,tokens_sd";

/// CSV, one row per task × method × trial; an sd of fewer than two trials is empty.
pub fn render_csv(table: &StudyTable) -> String {
    let mut csv = String::from(CSV_HEADER);
    csv.push('\n');
    for r in &table.rows {
        let fields = [
            csv_field(&r.task),
            csv_field(&r.method),
            r.trial.to_string(),
            r.manual_switches.n.to_string(),
            csv_number(r.manual_switches.mean),
            csv_sd(&r.manual_switches),
            csv_number(r.task_time_s.mean),
            csv_sd(&r.task_time_s),
            r.not_completed.to_string(),
            csv_number(r.switching_s.mean),
            csv_sd(&r.switching_s),
            csv_number(r.llm_calls.mean),
            csv_sd(&r.llm_calls),
            csv_number(r.tokens.mean),
            csv_sd(&r.tokens),
        ];
        csv.push_str(&fields.join(","));
        csv.push('\n');
    }
    csv
}

/// Trials by task, method (in the table's order), trial number and participant.
fn in_table_order(trials: &[TrialRecord]) -> Vec<&TrialRecord> {
    let mut sorted: Vec<&TrialRecord> = trials.iter().collect();
    sorted.sort_by(|a, b| {
        a.id.task
            .cmp(&b.id.task)
            .then_with(|| method_order(&a.id.method, &b.id.method))
            .then_with(|| a.id.trial.cmp(&b.id.trial))
            .then_with(|| a.id.participant.cmp(&b.id.participant))
    });
    sorted
}

/// CSV of every trial (for other statistics), sorted like the table.
pub fn render_trials_csv(trials: &[TrialRecord]) -> String {
    let sorted = in_table_order(trials);
    let mut csv = String::from(
        "participant,task,layout,trial,method,manual_switches,task_time_ms,completed,ended,\
         switching_ms,llm_calls,tokens,file\n",
    );
    for t in sorted {
        let m = &t.metrics;
        let fields = [
            csv_field(&t.id.participant),
            csv_field(&t.id.task),
            t.id.layout.map(|l| l.to_string()).unwrap_or_default(),
            t.id.trial.to_string(),
            csv_field(&t.id.method),
            m.manual_switches.to_string(),
            m.task_time_ms.to_string(),
            m.completed.to_string(),
            m.ended.to_string(),
            m.switching_ms.to_string(),
            m.llm_calls.to_string(),
            m.tokens.to_string(),
            csv_field(&t.file.display().to_string()),
        ];
        csv.push_str(&fields.join(","));
        csv.push('\n');
    }
    csv
}
