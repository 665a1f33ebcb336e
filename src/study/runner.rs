//! One participant's study on disk: what comes next (a trial, a questionnaire, or the end),
//! derived each time from the session logs and questionnaire files in the participant's
//! folder, and the study's acts on those files — repeat a trial, skip one, start a
//! questionnaire. Nothing is held in memory between trials, so quitting, a crash or a power cut
//! loses at most the trial in progress, and the same command continues where the files say.
//!
//! Driven by `lams study run` on a terminal, and by tests with simulated participants.

use super::schedule::{
    LoggedTrial, ScheduledTrial, TrialRepeated, TrialSkipped, TrialStatus, next, progress,
};
use crate::core::questionnaire::{Label, Questionnaire, labels};
use crate::session::methods::Method;
use crate::session::record::{LogHeader, read_header};
use crate::store::questionnaire::QuestionnaireLog;
use crate::store::session_log::{SessionLog, rfc3339};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the study does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Run this trial (index into the schedule); `interrupted` is the log of an earlier run of
    /// it that never ended, which [`Study::begin`] marks repeated.
    Trial {
        index: usize,
        trial: ScheduledTrial,
        interrupted: Option<PathBuf>,
    },
    /// Every trial of this task is settled and its questionnaire is not answered yet.
    Questionnaire {
        task: String,
        labels: Vec<Label>,
    },
    Complete,
}

/// Why a study act failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("there is no trial to repeat yet")]
    NothingToRepeat,
}

/// A participant's study: the schedule and the folder its files go to
/// (`<log dir>/<participant>/<task>/`).
#[derive(Debug, Clone)]
pub struct Study {
    pub participant: String,
    pub schedule: Vec<ScheduledTrial>,
    pub log_dir: PathBuf,
}

fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    rfc3339(secs)
}

fn jsonl_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            jsonl_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "jsonl") {
            out.push(path);
        }
    }
}

/// What the schedule needs of one log file, or `None` if it is not a session log.
fn logged_trial(path: &Path, text: &str) -> Option<LoggedTrial> {
    let start = read_header::<String>(text.lines().next()?).ok()?;
    let mut t = LoggedTrial {
        file: path.to_path_buf(),
        participant: start.header.participant,
        task: start.header.task,
        layout: start.header.layout,
        trial: start.header.trial,
        method: start.header.method,
        ended: false,
        skipped: None,
        repeated: false,
    };
    for line in text.lines().skip(1) {
        // Cheap tests first; only the study's own marks and the trial's end matter here.
        // A trial ended by quitting lams was not finished: the study runs it again.
        if line.contains("\"trial-end\"")
            && serde_json::from_str::<serde_json::Value>(line)
                .is_ok_and(|v| v["event"] == "trial-end" && v["reason"] != "quit")
        {
            t.ended = true;
        } else if line.contains("\"trial-repeated\"")
            && serde_json::from_str::<TrialRepeated>(line).is_ok()
        {
            t.repeated = true;
        } else if line.contains("\"trial-skipped\"")
            && let Ok(s) = serde_json::from_str::<TrialSkipped>(line)
        {
            t.skipped = Some(s.reason);
        }
    }
    Some(t)
}

fn append_line(path: &Path, line: &str) -> Result<(), StudyError> {
    let err = |source| StudyError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(err)?;
    // A log torn by a crash may lack its last newline: the mark starts a line of its own.
    let torn = std::fs::read(path)
        .map_err(err)?
        .last()
        .is_some_and(|b| *b != b'\n');
    let text = if torn {
        format!("\n{line}\n")
    } else {
        format!("{line}\n")
    };
    f.write_all(text.as_bytes()).map_err(err)?;
    f.sync_data().map_err(err)
}

impl Study {
    pub fn new(participant: &str, schedule: Vec<ScheduledTrial>, log_dir: &Path) -> Study {
        Study {
            participant: participant.to_string(),
            schedule,
            log_dir: log_dir.to_path_buf(),
        }
    }

    fn folder(&self) -> PathBuf {
        self.log_dir
            .join(crate::store::path_component(&self.participant))
    }

    fn files(&self) -> Vec<(PathBuf, String)> {
        let mut files = Vec::new();
        jsonl_files(&self.folder(), &mut files);
        files.sort();
        files
            .into_iter()
            .filter_map(|f| {
                let bytes = std::fs::read(&f).ok()?;
                Some((f, String::from_utf8_lossy(&bytes).into_owned()))
            })
            .collect()
    }

    /// The participant's session logs.
    pub fn logs(&self) -> Vec<LoggedTrial> {
        self.files()
            .iter()
            .filter_map(|(f, text)| logged_trial(f, text))
            .filter(|l| l.participant == self.participant)
            .collect()
    }

    /// The participant's questionnaires (any state).
    pub fn questionnaires(&self) -> Vec<Questionnaire> {
        self.files()
            .iter()
            .filter_map(|(f, text)| Questionnaire::parse(f, text).ok())
            .filter(|q| q.participant == self.participant)
            .collect()
    }

    pub fn status(&self) -> Vec<TrialStatus> {
        progress(&self.schedule, &self.logs())
    }

    /// The methods of `task` in the order the participant first met them.
    pub fn labels(&self, task: &str) -> Vec<Label> {
        let order: Vec<String> = self
            .schedule
            .iter()
            .filter(|t| t.task == task)
            .map(|t| t.method.to_string())
            .collect();
        labels(&order)
    }

    /// What comes next: the first task whose trials are all settled and whose questionnaire is
    /// not complete gets it before any later trial runs; else the first unsettled trial.
    pub fn next(&self) -> Next {
        let status = self.status();
        let upto = next(&status).unwrap_or(self.schedule.len());
        let answered: Vec<String> = self
            .questionnaires()
            .into_iter()
            .filter(|q| q.complete)
            .map(|q| q.task)
            .collect();
        let mut tasks: Vec<&str> = Vec::new();
        for t in &self.schedule {
            if !tasks.contains(&t.task.as_str()) {
                tasks.push(&t.task);
            }
        }
        for task in tasks {
            let settled = self
                .schedule
                .iter()
                .zip(&status)
                .filter(|(t, _)| t.task == task)
                .all(|(_, s)| s.is_settled());
            let before_next = self.schedule[..upto].iter().any(|t| t.task == task);
            if settled && before_next && !answered.iter().any(|a| a == task) {
                return Next::Questionnaire {
                    task: task.to_string(),
                    labels: self.labels(task),
                };
            }
        }
        match status.get(upto) {
            None => Next::Complete,
            Some(s) => Next::Trial {
                index: upto,
                trial: self.schedule[upto].clone(),
                interrupted: match s {
                    TrialStatus::Interrupted { file } => Some(file.clone()),
                    _ => None,
                },
            },
        }
    }

    /// Before running the trial of `next`: marks the log of an interrupted run repeated.
    pub fn begin(&self, next: &Next) -> Result<(), StudyError> {
        if let Next::Trial {
            interrupted: Some(file),
            ..
        } = next
        {
            self.mark_repeated(file, "interrupted")?;
        }
        Ok(())
    }

    fn mark_repeated(&self, file: &Path, reason: &str) -> Result<(), StudyError> {
        let line = serde_json::to_string(&TrialRepeated {
            at: now_rfc3339(),
            reason: reason.to_string(),
        })
        .unwrap_or_default();
        append_line(file, &line)
    }

    /// The experimenter repeats the last settled trial before the next one (a failed trial): its
    /// log is kept and marked repeated, so it runs next and only the repeat counts.
    pub fn repeat_last(&self) -> Result<ScheduledTrial, StudyError> {
        let status = self.status();
        let end = next(&status).unwrap_or(status.len());
        let (i, file) = (0..end)
            .rev()
            .find_map(|i| match &status[i] {
                TrialStatus::Done { file } | TrialStatus::Skipped { file, .. } => {
                    Some((i, file.clone()))
                }
                _ => None,
            })
            .ok_or(StudyError::NothingToRepeat)?;
        self.mark_repeated(&file, "experimenter")?;
        Ok(self.schedule[i].clone())
    }

    /// The header of a scheduled trial's log.
    pub fn header(trial: &ScheduledTrial) -> LogHeader {
        LogHeader {
            participant: trial.participant.clone(),
            task: trial.task.clone(),
            layout: trial.layout,
            trial: Some(trial.trial),
            method: trial.method,
        }
    }

    /// A new session log for a scheduled trial (never replacing a file).
    pub fn create_log(&self, trial: &ScheduledTrial) -> Result<SessionLog, StudyError> {
        let header = Study::header(trial);
        let (folders, stem) = header.filing();
        SessionLog::create(&self.log_dir, folders, &stem, |t| header.start(t)).map_err(|source| {
            StudyError::Write {
                path: self.log_dir.clone(),
                source,
            }
        })
    }

    /// Skips a scheduled trial: a log with its header and the reason, and no trial.
    pub fn skip(&self, trial: &ScheduledTrial, reason: &str) -> Result<PathBuf, StudyError> {
        let mut log = self.create_log(trial)?;
        let path = log.path().to_path_buf();
        log.record(&TrialSkipped {
            at: now_rfc3339(),
            reason: reason.to_string(),
        })
        .map_err(|source| StudyError::Write {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }

    /// Starts the questionnaire of `task`, beside the task's logs.
    pub fn questionnaire(&self, task: &str) -> Result<QuestionnaireLog, StudyError> {
        let dir = self.folder().join(crate::store::path_component(task));
        QuestionnaireLog::create(
            &dir,
            &self.participant,
            task,
            &now_rfc3339(),
            &self.labels(task),
        )
        .map_err(|source| StudyError::Write { path: dir, source })
    }

    /// Where a method's learning for a task is kept in a study: LAMS in the file `lams run`
    /// and `lams rules` use; any other learning method in one of its own, so nothing a method
    /// learns reaches another (the paper's protocol).
    pub fn learning_path(
        data_dir: &Path,
        participant: &str,
        task: &str,
        method: Method,
    ) -> PathBuf {
        if method == Method::Lams {
            crate::store::learning::path(data_dir, participant, task)
        } else {
            crate::store::learning::path(data_dir, participant, &format!("{task}.{method}"))
        }
    }
}
