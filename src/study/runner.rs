//! One participant's study on disk: what comes next (a trial, a questionnaire, or the end),
//! derived each time from the session logs and questionnaire files in the participant's
//! folder, and the study's acts on those files — repeat a trial, skip one, start a
//! questionnaire. Nothing is held in memory between trials, so quitting, a crash or a power cut
//! loses at most the trial in progress, and the same command continues where the files say.
//!
//! Driven by `lams study run` on a terminal (what it does next is `study::workflow`'s), and by
//! tests with simulated participants.

use super::schedule::{LoggedTrial, ScheduledTrial, TrialStatus, next, progress};
use crate::core::questionnaire::{Label, Questionnaire, labels};
use crate::session::methods::Method;
use crate::session::record::{
    LogHeader, LogMarks, LogSettings, REPEATED, SKIPPED, TrialMarkUndone, TrialRepeated,
    TrialSkipped, read_header,
};
use crate::store::questionnaire::QuestionnaireLog;
use crate::store::session_log::{SessionLog, now_rfc3339};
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
    #[error("trial {0} has no mark to undo")]
    NothingToUndo(usize),
}

/// A participant's study: the schedule and the folder its files go to
/// (`<log dir>/<participant>/<task>/`).
#[derive(Debug, Clone)]
pub struct Study {
    pub participant: String,
    pub schedule: Vec<ScheduledTrial>,
    pub log_dir: PathBuf,
    /// The settings the study runs under, written at the top of every log.
    pub settings: LogSettings,
}

/// What the schedule needs of one log file (`path`, its `text`), or `None` if it is not a
/// session log (or is a skip record whose skip was undone): how a resumed study reads the
/// participant's folder.
pub fn logged_trial(path: &Path, text: &str) -> Option<LoggedTrial> {
    let start = read_header::<String>(text.lines().next()?).ok()?;
    let marks = LogMarks::of(text);
    if marks.withdrawn {
        // A skip undone: no trial and no skip.
        return None;
    }
    Some(LoggedTrial {
        file: path.to_path_buf(),
        participant: start.header.participant,
        task: start.header.task,
        layout: start.header.layout,
        trial: start.header.trial,
        method: start.header.method,
        ended: marks.ended,
        skipped: marks.skipped,
        repeated: marks.repeated,
    })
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
            settings: LogSettings::default(),
        }
    }

    /// The study under `settings` (the profile and what it changes), for every log it starts.
    pub fn with_settings(mut self, settings: LogSettings) -> Study {
        self.settings = settings;
        self
    }

    fn folder(&self) -> PathBuf {
        self.log_dir
            .join(crate::store::path_component(&self.participant))
    }

    /// The participant's session logs and questionnaires (one per task: its files merged),
    /// each file read once.
    fn read(&self) -> (Vec<LoggedTrial>, Vec<Questionnaire>) {
        let folder = self.folder();
        // A participant who has not started yet has no folder.
        let files = if folder.is_dir() {
            crate::report::find_logs(&folder).map_or_else(|_| Vec::new(), |(files, _)| files)
        } else {
            Vec::new()
        };
        let mut logs = Vec::new();
        let mut questionnaires = Vec::new();
        for f in files {
            let Ok(bytes) = std::fs::read(&f) else {
                continue;
            };
            let text = String::from_utf8_lossy(&bytes);
            if let Some(l) = logged_trial(&f, &text) {
                logs.push(l);
            } else if let Ok(q) = Questionnaire::parse(&f, &text) {
                questionnaires.push(q);
            }
        }
        logs.retain(|l| l.participant == self.participant);
        questionnaires.retain(|q| q.participant == self.participant);
        (logs, crate::core::questionnaire::merge(questionnaires))
    }

    pub fn status(&self) -> Vec<TrialStatus> {
        progress(&self.schedule, &self.read().0)
    }

    /// What comes next; see [`Study::state`].
    pub fn next(&self) -> Next {
        self.state().1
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

    /// Every trial's status and what comes next, from one read of the files: the first task
    /// whose trials are all settled and whose questionnaire is not complete gets it before any
    /// later trial runs; else the first unsettled trial.
    pub fn state(&self) -> (Vec<TrialStatus>, Next) {
        let (logs, questionnaires) = self.read();
        let status = progress(&self.schedule, &logs);
        let upto = next(&status).unwrap_or(self.schedule.len());
        let answered: Vec<String> = questionnaires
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
                let next = Next::Questionnaire {
                    task: task.to_string(),
                    labels: self.labels(task),
                };
                return (status, next);
            }
        }
        let next = match status.get(upto) {
            None => Next::Complete,
            Some(s) => Next::Trial {
                index: upto,
                trial: self.schedule[upto].clone(),
                interrupted: match s {
                    TrialStatus::Interrupted { file } => Some(file.clone()),
                    _ => None,
                },
            },
        };
        (status, next)
    }

    /// Before running the trial of `next`: marks the log of an interrupted run repeated.
    pub fn begin(&self, next: &Next) -> Result<(), StudyError> {
        if let Next::Trial {
            interrupted: Some(file),
            ..
        } = next
        {
            self.mark_interrupted(file)?;
        }
        Ok(())
    }

    /// Marks `file`, the log of an earlier run of the next trial that never ended, repeated:
    /// the trial runs again.
    pub fn mark_interrupted(&self, file: &Path) -> Result<(), StudyError> {
        self.mark_repeated(file, "interrupted")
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

    /// Undoes the experimenter's last mark, before the next trial started: a repeat of
    /// `trial` (its newest log that was finished or skipped and is marked repeated counts
    /// again), or the skip of `trial` (its skip record no longer counts; the trial is to run).
    /// The undo is a line appended to that log; the mark stays in it. Returns the log.
    pub fn undo(&self, undo: &super::workflow::Undo) -> Result<PathBuf, StudyError> {
        use super::workflow::Undo;
        let (trial, mark) = match undo {
            Undo::Repeat { trial } => (trial, REPEATED),
            Undo::Skip { trial } => (trial, SKIPPED),
        };
        let (logs, _) = self.read();
        let mut mine: Vec<&LoggedTrial> = logs
            .iter()
            .filter(|l| {
                l.task == trial.task
                    && l.trial == Some(trial.trial)
                    && l.method == trial.method.to_string()
            })
            .collect();
        mine.sort_by(|a, b| a.file.cmp(&b.file));
        let file = mine
            .iter()
            .rev()
            .find(|l| match undo {
                Undo::Repeat { .. } => l.repeated && (l.ended || l.skipped.is_some()),
                Undo::Skip { .. } => !l.repeated && l.skipped.is_some(),
            })
            .map(|l| l.file.clone())
            .ok_or(StudyError::NothingToUndo(trial.number))?;
        let line = serde_json::to_string(&TrialMarkUndone {
            at: now_rfc3339(),
            mark: mark.to_string(),
        })
        .unwrap_or_default();
        append_line(&file, &line)?;
        Ok(file)
    }

    /// The header of a scheduled trial's log.
    pub fn header(trial: &ScheduledTrial) -> LogHeader {
        LogHeader {
            participant: trial.participant.clone(),
            task: trial.task.clone(),
            layout: trial.layout,
            trial: Some(trial.trial),
            method: trial.method,
            drawn: None,
        }
    }

    /// A new session log for a scheduled trial (never replacing a file).
    pub fn create_log(&self, trial: &ScheduledTrial) -> Result<SessionLog, StudyError> {
        let header = Study::header(trial);
        let (folders, stem) = header.filing();
        SessionLog::create(&self.log_dir, folders, &stem, |t| {
            header.start(t, &self.settings)
        })
        .map_err(|source| StudyError::Write {
            path: self.log_dir.clone(),
            source,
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

    /// What the participant has answered of `task`'s questionnaire so far, over every file of
    /// it (merged: a questionnaire broken off is resumed with these answers kept), if any.
    pub fn answered(&self, task: &str) -> Option<Questionnaire> {
        self.read().1.into_iter().find(|q| q.task == task)
    }

    /// Starts the questionnaire of `task`, beside the task's logs: always a new file (one
    /// broken off is resumed in a new file; [`Study::answered`] has what it held).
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

    /// Appends a pre-flight's record to the participant's pre-flight file
    /// (`<log dir>/<participant>/preflight.jsonl`, beside the task folders; neither a session
    /// log nor a questionnaire, so what comes next is read as before).
    pub fn record_preflight(
        &self,
        record: &super::preflight::PreflightRecord,
    ) -> Result<PathBuf, StudyError> {
        let folder = self.folder();
        let path = folder.join(super::preflight::FILE);
        let err = |source| StudyError::Write {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(&folder).map_err(err)?;
        if !path.exists() {
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(err)?;
        }
        let line = serde_json::to_string(record).unwrap_or_default();
        append_line(&path, &line)?;
        Ok(path)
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
            crate::store::learning::method_path(data_dir, participant, task, method)
        }
    }
}
