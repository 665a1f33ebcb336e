//! `lams report`: turns a folder of session logs into the study's table (Markdown and CSV), the
//! paper's figure (SVG and PNG) and, on request, paired Wilcoxon tests with Holm correction.
//!
//! # Metrics, per trial (one log file)
//! - **Manual switches**: `trial-end.switches`; without a `trial-end` (crash), the `total` of
//!   the last `manual-switches` record; without either, 0.
//! - **Task time**: `at_ms` of the first `task-complete`, else of `trial-end`, else the largest
//!   `at_ms` in the log, minus `at_ms` of `trial-start` (0 if there is none). The trial counts as
//!   *not completed* unless it has a `task-complete` event or `trial-end.success` is true.
//! - **Time spent switching**: the sum of the durations of the *switching runs*. A run opens at
//!   a `mode-change` whose `initiator` is `manual` or `grouped` while no run is open; it
//!   starts at the latest `stop` (any reason) logged since the last movement or the last run,
//!   or at that mode change itself if there is none. Further `manual`/`grouped` changes extend
//!   it. It closes at the first of: a `manual-switches` record or a `stick` event with a
//!   deflection (the movement that counts the switches: the run ends there if it holds a
//!   `manual` change, else at its last `grouped` change); a `mode-change` by any other
//!   initiator, `task-complete`, `trial-end` or the end of the log (ending at its last change).
//! - **LLM calls**: the number of `llm-request` events (both kinds, mode and rules).
//! - **Tokens**: the sum of `llm-answer.tokens`.
//!
//! Table cells are mean ± sample sd (n − 1) over the participants of a task × method × trial;
//! the sd of a single trial is left out. Logs are read tolerantly: see [`log`].

pub mod figure;
pub mod glmm;
pub mod log;
pub mod multinomial;
pub mod preferences;
pub mod rotation;
pub mod stats;
pub mod table;

pub use figure::{Figure, layout_figure, render_png, render_svg};
pub use log::{TrialId, TrialMetrics, TrialRecord, parse_log, read_log};
pub use stats::{PairTest, Wilcoxon, erfc, holm, pairwise_tests, wilcoxon};
pub use table::{
    PUBLISHED, StudyTable, Summary, render_comparison, render_csv, render_markdown,
    render_published, render_trials_csv,
};

use crate::core::questionnaire::Questionnaire;
use crate::session::record::LogMarks;
use std::fmt;
use std::path::{Path, PathBuf};

/// Something in a log that the report worked around.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogWarning {
    pub file: PathBuf,
    /// 1-based; `None` for the file as a whole.
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for LogWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{line}: {}", self.file.display(), self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

/// Why a report could not be made (a log that cannot be used is a warning, not an error).
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}: not a lams session log: {message}", path.display())]
    NotALog {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: no usable session logs (*.jsonl) found{}", dir.display(),
        if *skipped > 0 { format!("; {skipped} skipped, see the warnings") } else { String::new() })]
    NoTrials {
        dir: PathBuf,
        skipped: usize,
        warnings: Vec<LogWarning>,
    },
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Png {
        path: PathBuf,
        source: figure::PngError,
    },
    #[error("{}: cannot use this font (not a TrueType/OpenType file?)", path.display())]
    Font { path: PathBuf },
    #[error("figure size {width}×{height} is outside 200..=4000 pixels a side")]
    FigureSize { width: u32, height: u32 },
}

/// Where the PNG's text font comes from.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum FontSource {
    /// The first of [`figure::FONT_CANDIDATES`] that exists; none: a PNG without text.
    #[default]
    System,
    /// This TTF/OTF file (an error if it cannot be used).
    File(PathBuf),
    /// A PNG without text.
    NoText,
}

/// What `lams report` makes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportOptions {
    /// Also run the Wilcoxon tests (`--stats`).
    pub stats: bool,
    /// Figure size in pixels.
    pub width: u32,
    pub height: u32,
    pub font: FontSource,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            stats: false,
            width: 960,
            height: 480,
            font: FontSource::System,
        }
    }
}

/// What a report read and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// Trials in the table.
    pub trials: usize,
    /// Files skipped whole (not a log, unreadable, duplicate trial).
    pub skipped: usize,
    /// Logs of trials that were run again (their repeats count instead).
    pub repeated: usize,
    /// What was left without a counted log by a skip or a repeat ([`uncounted_lines`]).
    pub uncounted: Vec<String>,
    pub warnings: Vec<LogWarning>,
    /// Files written, in order.
    pub written: Vec<PathBuf>,
    /// The font used for the PNG's text; `None`: the PNG has no text.
    pub png_font: Option<PathBuf>,
    pub table: StudyTable,
    pub tests: Option<Vec<PairTest>>,
    /// Per task and question, from the questionnaires found beside the logs.
    pub preferences: Vec<preferences::PreferenceRow>,
}

impl fmt::Display for ReportSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        writeln!(
            f,
            "{} trials read{}",
            self.trials,
            match self.skipped {
                0 => String::new(),
                1 => ", 1 file skipped".into(),
                n => format!(", {n} files skipped"),
            }
        )?;
        match self.repeated {
            0 => {}
            1 => writeln!(
                f,
                "1 repeated trial log not counted: its repeat counts instead"
            )?,
            n => writeln!(
                f,
                "{n} repeated trial logs not counted: their repeats count instead"
            )?,
        }
        for line in &self.uncounted {
            writeln!(f, "{line}")?;
        }
        if self.png_font.is_none() {
            writeln!(
                f,
                "note: no TrueType font found (install fonts-dejavu-core or pass one); \
                 the PNG has no text, the SVG has"
            )?;
        }
        for p in &self.written {
            writeln!(f, "wrote {}", p.display())?;
        }
        Ok(())
    }
}

/// Every `*.jsonl` file under `dir`, recursively, sorted (or `dir` itself if it is a file).
/// Unreadable sub-folders are warnings.
pub fn find_logs(dir: &Path) -> Result<(Vec<PathBuf>, Vec<LogWarning>), ReportError> {
    if dir.is_file() {
        return Ok((vec![dir.to_path_buf()], Vec::new()));
    }
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let mut pending = vec![dir.to_path_buf()];
    let mut first = true;
    while let Some(folder) = pending.pop() {
        let entries = match std::fs::read_dir(&folder) {
            Ok(entries) => entries,
            Err(source) if first => {
                return Err(ReportError::Read {
                    path: folder,
                    source,
                });
            }
            Err(e) => {
                warnings.push(LogWarning {
                    file: folder,
                    line: None,
                    message: format!("cannot read this folder: {e}; skipped"),
                });
                continue;
            }
        };
        first = false;
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(kind) = entry.file_type() else {
                continue;
            };
            // Follow symlinked files but not symlinked folders (no loops).
            if kind.is_dir() {
                pending.push(path);
            } else if path.extension().is_some_and(|e| e == "jsonl") && path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    Ok((files, warnings))
}

/// What a `.jsonl` file under the logs folder is.
enum LogKind {
    /// A trial's session log, to count.
    Trial,
    /// A session log whose trial was run again (`trial-repeated`): the repeat counts.
    Repeated,
    /// A study's record of a skipped trial (`trial-skipped`), or one whose skip was undone: no
    /// trial in it.
    Skipped,
    /// A preference questionnaire.
    Questionnaire,
    /// A study's pre-flight checks (`preflight.jsonl`): no trial in it.
    Preflight,
}

/// Classifies a file by its first line and its study marks.
fn log_kind(text: &str) -> LogKind {
    let first = text
        .lines()
        .next()
        .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok());
    match first.as_ref().map(|v| &v["event"]) {
        Some(e) if e == "questionnaire-start" => return LogKind::Questionnaire,
        // `study run`'s pre-flight file (`study::preflight`).
        Some(e) if e == "preflight" => return LogKind::Preflight,
        _ => {}
    }
    let marks = LogMarks::of(text);
    if marks.skipped.is_some() || marks.withdrawn {
        LogKind::Skipped
    } else if marks.repeated {
        LogKind::Repeated
    } else {
        LogKind::Trial
    }
}

/// A log that is not counted: a trial repeated (its repeat counts, if there is one) or a
/// skip record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Uncounted {
    pub file: PathBuf,
    pub id: TrialId,
    /// The skip's reason; `None` for a repeated trial.
    pub skipped: Option<String>,
}

impl TrialId {
    /// "P01 · water-pouring · trial 1 · lams".
    fn condition(&self) -> String {
        format!(
            "{} · {} · trial {} · {}",
            self.participant, self.task, self.trial, self.method
        )
    }
}

/// What the report says of the logs it did not count, beyond their number: each condition
/// (participant, task, trial, method) left without a counted log by a skip or a repeat never
/// run, and each cell of the table (task, method, trial) whose every log was repeated or
/// skipped. One line each.
pub fn uncounted_lines(trials: &[TrialRecord], uncounted: &[Uncounted]) -> Vec<String> {
    let counted = |u: &Uncounted| {
        trials.iter().any(|t| {
            t.id.participant == u.id.participant
                && t.id.task == u.id.task
                && t.id.trial == u.id.trial
                && t.id.method == u.id.method
        })
    };
    let mut lines = Vec::new();
    let mut seen: Vec<&TrialId> = Vec::new();
    for u in uncounted.iter().filter(|u| !counted(u)) {
        let same = |k: &&TrialId| {
            k.participant == u.id.participant
                && k.task == u.id.task
                && k.trial == u.id.trial
                && k.method == u.id.method
        };
        if seen.iter().any(same) {
            continue;
        }
        seen.push(&u.id);
        // The condition's skip, if it has one, says why.
        let skip = uncounted
            .iter()
            .filter(|o| same(&&o.id))
            .find_map(|o| o.skipped.as_deref());
        lines.push(match skip {
            Some(reason) => format!(
                "{}: skipped ({reason}); no log counts for it",
                u.id.condition()
            ),
            None => format!(
                "{}: repeated, and no repeat is logged; no log counts for it",
                u.id.condition()
            ),
        });
    }
    let mut cells: Vec<(&str, &str, u64)> = Vec::new();
    for u in uncounted {
        let cell = (u.id.task.as_str(), u.id.method.as_str(), u.id.trial);
        let any = trials
            .iter()
            .any(|t| t.id.task == cell.0 && t.id.method == cell.1 && t.id.trial == cell.2);
        if !any && !cells.contains(&cell) {
            cells.push(cell);
        }
    }
    cells.sort();
    for (task, method, trial) in cells {
        lines.push(format!(
            "{task} · {method} · trial {trial}: no log counted in this cell; every log of it \
             was repeated or skipped"
        ));
    }
    lines
}

/// Every trial log under `dir`: what `read_logs` found.
pub struct LogsRead {
    pub trials: Vec<TrialRecord>,
    /// Each trial's rotation counts, by its file.
    pub rotations: std::collections::HashMap<PathBuf, rotation::RotationCounts>,
    /// The questionnaires found, one per participant and task (a participant's files of a task
    /// merged; each merge is warned about).
    pub questionnaires: Vec<Questionnaire>,
    /// Files skipped whole (not a log, unreadable, duplicate trial).
    pub skipped: usize,
    /// Logs of trials that were run again, not counted.
    pub repeated: usize,
    /// The repeated logs and the skip records, with their trials.
    pub uncounted: Vec<Uncounted>,
    pub warnings: Vec<LogWarning>,
}

/// Reads every log under `dir`. Unusable files and duplicate trials (same participant, task,
/// trial and method: the first file in path order is kept) become warnings. Logs marked
/// repeated, skip records and questionnaires are not trials.
pub fn read_logs(dir: &Path) -> Result<LogsRead, ReportError> {
    let (files, mut warnings) = find_logs(dir)?;
    let mut trials: Vec<TrialRecord> = Vec::new();
    let mut rotations = std::collections::HashMap::new();
    let mut questionnaires = Vec::new();
    let mut skipped = 0;
    let mut repeated = 0;
    let mut uncounted = Vec::new();
    for file in files {
        // Each file is read once: its kind, its trial, its rotation counts or its answers.
        let mut counts = None;
        let parsed = std::fs::read(&file)
            .map_err(|source| ReportError::Read {
                path: file.clone(),
                source,
            })
            .and_then(|bytes| {
                let text = String::from_utf8_lossy(&bytes);
                match log_kind(&text) {
                    LogKind::Trial => {
                        counts = Some(rotation::count_log(&text));
                        parse_log(&file, &text).map(Some)
                    }
                    LogKind::Repeated => {
                        repeated += 1;
                        if let Ok(id) = log::trial_id(&file, 1, text.lines().next().unwrap_or("")) {
                            uncounted.push(Uncounted {
                                file: file.clone(),
                                id,
                                skipped: None,
                            });
                        }
                        Ok(None)
                    }
                    LogKind::Questionnaire => {
                        match Questionnaire::parse(&file, &text) {
                            Ok(q) => questionnaires.push(q),
                            Err(e) => warnings.push(LogWarning {
                                file: file.clone(),
                                line: None,
                                message: format!("{e}; skipped"),
                            }),
                        }
                        Ok(None)
                    }
                    LogKind::Preflight => Ok(None),
                    LogKind::Skipped => {
                        let marks = LogMarks::of(&text);
                        if let (Some(reason), Ok(id)) = (
                            marks.skipped,
                            log::trial_id(&file, 1, text.lines().next().unwrap_or("")),
                        ) {
                            uncounted.push(Uncounted {
                                file: file.clone(),
                                id,
                                skipped: Some(reason),
                            });
                        }
                        Ok(None)
                    }
                }
            });
        match parsed {
            Ok(None) => {}
            Ok(Some((record, mut w))) => {
                warnings.append(&mut w);
                let same = |t: &&TrialRecord| {
                    t.id.participant == record.id.participant
                        && t.id.task == record.id.task
                        && t.id.trial == record.id.trial
                        && t.id.method == record.id.method
                };
                if let Some(kept) = trials.iter().find(same) {
                    warnings.push(LogWarning {
                        file: file.clone(),
                        line: None,
                        message: format!(
                            "same participant, task, trial and method as {}; skipped",
                            kept.file.display()
                        ),
                    });
                    skipped += 1;
                } else {
                    if let Some(c) = counts {
                        rotations.insert(file.clone(), c);
                    }
                    trials.push(record);
                }
            }
            Err(ReportError::NotALog { line, message, .. }) => {
                warnings.push(LogWarning {
                    file,
                    line: Some(line),
                    message: format!("not a lams session log ({message}); skipped"),
                });
                skipped += 1;
            }
            Err(ReportError::Read { source, .. }) => {
                warnings.push(LogWarning {
                    file,
                    line: None,
                    message: format!("cannot read: {source}; skipped"),
                });
                skipped += 1;
            }
            Err(e) => {
                warnings.push(LogWarning {
                    file,
                    line: None,
                    message: format!("{e}; skipped"),
                });
                skipped += 1;
            }
        }
    }
    let (questionnaires, mut older) = preferences::merged(questionnaires);
    warnings.append(&mut older);
    Ok(LogsRead {
        trials,
        rotations,
        questionnaires,
        skipped,
        repeated,
        uncounted,
        warnings,
    })
}

/// File names the report writes into its output folder.
pub const OUTPUTS: &[&str] = &[
    "report.md",
    "report.csv",
    "trials.csv",
    "switches.svg",
    "switches.png",
    "stats.csv",
    "rotation.csv",
    "glmm.csv",
    "glmm.R",
    "preferences.csv",
    "preferences.svg",
    "preferences.png",
];

/// Reads the logs under `logs`, writes the report into the folder `out` (created if needed):
/// `report.md` (table, and the tests with `stats`), `report.csv`, `trials.csv` (one row per
/// trial), `switches.svg`, `switches.png` and, with `stats`, `stats.csv`.
pub fn report(logs: &Path, out: &Path, opts: &ReportOptions) -> Result<ReportSummary, ReportError> {
    if !figure::SIZE_RANGE.contains(&opts.width) || !figure::SIZE_RANGE.contains(&opts.height) {
        return Err(ReportError::FigureSize {
            width: opts.width,
            height: opts.height,
        });
    }
    let LogsRead {
        trials,
        rotations,
        questionnaires,
        skipped,
        repeated,
        uncounted,
        warnings,
    } = read_logs(logs)?;
    if trials.is_empty() {
        return Err(ReportError::NoTrials {
            dir: logs.to_path_buf(),
            skipped,
            warnings,
        });
    }
    let (png_font, font_bytes) = match &opts.font {
        FontSource::System => match figure::find_system_font() {
            Some((path, bytes)) => (Some(path), Some(bytes)),
            None => (None, None),
        },
        FontSource::File(path) => match figure::load_font(path) {
            Some(bytes) => (Some(path.clone()), Some(bytes)),
            None => return Err(ReportError::Font { path: path.clone() }),
        },
        FontSource::NoText => (None, None),
    };

    let table = StudyTable::aggregate(&trials);
    let tests = opts.stats.then(|| pairwise_tests(&trials));
    let mut markdown = format!(
        "# Study report\n\n{} trials from `{}`.\n\n",
        trials.len(),
        logs.display()
    );
    let uncounted = uncounted_lines(&trials, &uncounted);
    if !uncounted.is_empty() {
        markdown.push_str("Not counted:\n\n");
        for line in &uncounted {
            markdown.push_str(&format!("- {line}\n"));
        }
        markdown.push('\n');
    }
    markdown.push_str(&render_markdown(&table));
    if let Some(tests) = &tests {
        markdown.push('\n');
        markdown.push_str(&stats::render_stats_markdown(tests));
    }
    let rotations = rotation::aggregate(&trials, |t| rotations.get(&t.file).copied());
    markdown.push('\n');
    markdown.push_str(&rotation::render_markdown(&rotations));
    let preferences = preferences::aggregate(&questionnaires);
    if !preferences.is_empty() {
        markdown.push('\n');
        markdown.push_str(&preferences::render_markdown(&preferences));
    }
    markdown.push_str(
        "\n## GLMM\n\n`glmm.csv` has one row per trial (participant, task, method, trial, switches); \
         `Rscript glmm.R` in this folder fits the paper's `glmer(switches ~ method * trial + task + \
         (1 | participant), family = poisson)` for LAMS against Static LLM (`Rscript glmm.R A B` \
         for two other methods; needs R's lme4).\n",
    );
    let figure = layout_figure(&table, opts.width, opts.height);
    let png = render_png(&figure, font_bytes.as_deref()).map_err(|source| ReportError::Png {
        path: out.join("switches.png"),
        source,
    })?;

    std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let mut write = |name: &str, bytes: &[u8]| -> Result<(), ReportError> {
        let path = out.join(name);
        std::fs::write(&path, bytes).map_err(|source| ReportError::Write {
            path: path.clone(),
            source,
        })?;
        written.push(path);
        Ok(())
    };
    write("report.md", markdown.as_bytes())?;
    write("report.csv", render_csv(&table).as_bytes())?;
    write("trials.csv", render_trials_csv(&trials).as_bytes())?;
    write("switches.svg", render_svg(&figure).as_bytes())?;
    write("switches.png", &png)?;
    if let Some(tests) = &tests {
        write("stats.csv", stats::render_stats_csv(tests).as_bytes())?;
    }
    write("rotation.csv", rotation::render_csv(&rotations).as_bytes())?;
    write("glmm.csv", glmm::render_csv(&trials).as_bytes())?;
    write("glmm.R", glmm::SCRIPT.as_bytes())?;
    if !preferences.is_empty() {
        let chart = figure::layout_bars(&preferences::chart(&preferences), opts.width, opts.height);
        let png = render_png(&chart, font_bytes.as_deref()).map_err(|source| ReportError::Png {
            path: out.join("preferences.png"),
            source,
        })?;
        write(
            "preferences.csv",
            preferences::render_csv(&preferences).as_bytes(),
        )?;
        write("preferences.svg", render_svg(&chart).as_bytes())?;
        write("preferences.png", &png)?;
    }
    Ok(ReportSummary {
        trials: trials.len(),
        skipped,
        repeated,
        uncounted,
        warnings,
        written,
        png_font,
        table,
        tests,
        preferences,
    })
}
