//! A participant's study schedule and where they are in it. The schedule comes from the plan:
//! for each task, for each trial on its own layout, the methods in that participant's
//! counterbalanced order. Progress is derived from the session logs on disk, never from
//! memory, so a study resumes after a quit, a crash or a power cut at the first trial that has
//! no finished log.
//!
//! What a log says about its trial: it ended (`trial-end`), it was skipped (a `trial-skipped`
//! line with the experimenter's reason, and no trial in it), or it was repeated (a
//! `trial-repeated` line appended when the experimenter chose to run the trial again, or when
//! a study resumed after the trial was interrupted). A repeated log is kept, and only the
//! repeat counts.

use super::plan::PlanRow;
use crate::session::methods::Method;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One trial of the schedule.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScheduledTrial {
    /// 1-based position in the participant's whole schedule.
    pub number: usize,
    pub participant: String,
    pub task: String,
    pub layout: usize,
    /// 1-based trial of the task.
    pub trial: u32,
    /// 1-based position of the method within the trial.
    pub position: usize,
    pub method: Method,
}

/// A task of the study and the layout of each of its trials (trial 1 on the first).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StudyTask {
    pub name: String,
    pub layouts: Vec<usize>,
}

/// Why there is no schedule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    #[error("the plan has no rows for participant {0}")]
    UnknownParticipant(String),
    #[error("the plan has no order for {participant} in trial {trial}")]
    MissingTrial { participant: String, trial: u32 },
    #[error("task {task} has layouts for {layouts} trials; the plan has {trials}")]
    Layouts {
        task: String,
        layouts: usize,
        trials: u32,
    },
}

/// The participant's schedule: tasks in order, each task's trials in order, each trial's
/// methods in the plan's order for that participant and trial.
pub fn schedule(
    plan: &[PlanRow],
    participant: &str,
    tasks: &[StudyTask],
) -> Result<Vec<ScheduledTrial>, ScheduleError> {
    let rows: Vec<&PlanRow> = plan
        .iter()
        .filter(|r| r.participant == participant)
        .collect();
    if rows.is_empty() {
        return Err(ScheduleError::UnknownParticipant(participant.to_string()));
    }
    let trials = rows.iter().map(|r| r.trial).max().unwrap_or(0);
    let mut out = Vec::new();
    for task in tasks {
        if (task.layouts.len() as u32) < trials {
            return Err(ScheduleError::Layouts {
                task: task.name.clone(),
                layouts: task.layouts.len(),
                trials,
            });
        }
        for trial in 1..=trials {
            let row =
                rows.iter()
                    .find(|r| r.trial == trial)
                    .ok_or(ScheduleError::MissingTrial {
                        participant: participant.to_string(),
                        trial,
                    })?;
            for (i, method) in row.order.iter().enumerate() {
                out.push(ScheduledTrial {
                    number: out.len() + 1,
                    participant: participant.to_string(),
                    task: task.name.clone(),
                    layout: task.layouts[trial as usize - 1],
                    trial,
                    position: i + 1,
                    method: *method,
                });
            }
        }
    }
    Ok(out)
}

/// A session log on disk as the schedule sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoggedTrial {
    pub file: PathBuf,
    pub participant: String,
    pub task: String,
    pub layout: usize,
    pub trial: Option<u32>,
    /// As the log names it (a log of another lams version may name a method this one lacks).
    pub method: String,
    /// It has its `trial-end`.
    pub ended: bool,
    /// It is a skip record, with the reason.
    pub skipped: Option<String>,
    /// It was repeated (it does not count).
    pub repeated: bool,
}

impl LoggedTrial {
    fn is_of(&self, t: &ScheduledTrial) -> bool {
        self.participant == t.participant
            && self.task == t.task
            && self.trial == Some(t.trial)
            && self.method == t.method.to_string()
    }
}

/// Where a scheduled trial stands.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrialStatus {
    Pending,
    /// Its log has a `trial-end`.
    Done {
        file: PathBuf,
    },
    Skipped {
        file: PathBuf,
        reason: String,
    },
    /// A log without `trial-end` (quit or crash mid-trial): it runs again, and that log is
    /// marked repeated when it does.
    Interrupted {
        file: PathBuf,
    },
}

impl TrialStatus {
    /// Finished one way or another: the study goes past it.
    pub fn is_settled(&self) -> bool {
        matches!(self, TrialStatus::Done { .. } | TrialStatus::Skipped { .. })
    }
}

/// The status of every scheduled trial, from the logs. Among a trial's logs that were not
/// repeated, a finished or skipped one settles it (the newest, by file name, if several);
/// else an unfinished one makes it interrupted.
pub fn progress(schedule: &[ScheduledTrial], logs: &[LoggedTrial]) -> Vec<TrialStatus> {
    schedule
        .iter()
        .map(|t| {
            let mut mine: Vec<&LoggedTrial> =
                logs.iter().filter(|l| l.is_of(t) && !l.repeated).collect();
            mine.sort_by(|a, b| a.file.cmp(&b.file));
            if let Some(l) = mine.iter().rev().find(|l| l.ended || l.skipped.is_some()) {
                return match &l.skipped {
                    Some(reason) => TrialStatus::Skipped {
                        file: l.file.clone(),
                        reason: reason.clone(),
                    },
                    None => TrialStatus::Done {
                        file: l.file.clone(),
                    },
                };
            }
            match mine.last() {
                Some(l) => TrialStatus::Interrupted {
                    file: l.file.clone(),
                },
                None => TrialStatus::Pending,
            }
        })
        .collect()
}

/// The first trial the study has still to run (index into the schedule), if any.
pub fn next(status: &[TrialStatus]) -> Option<usize> {
    status.iter().position(|s| !s.is_settled())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::plan::plan;

    fn methods() -> Vec<Method> {
        vec![
            Method::Lams,
            Method::StaticLlm,
            Method::Heuristic,
            Method::Grouped,
        ]
    }

    fn tasks() -> Vec<StudyTask> {
        vec![
            StudyTask {
                name: "water-pouring".into(),
                layouts: vec![0, 1, 2],
            },
            StudyTask {
                name: "book-storage".into(),
                layouts: vec![0, 1, 2],
            },
        ]
    }

    #[test]
    fn the_schedule_walks_tasks_trials_and_the_participants_orders() {
        let rows = plan(&methods(), 8, 3);
        let s = schedule(&rows, "P03", &tasks()).unwrap();
        assert_eq!(s.len(), 24);
        assert_eq!(s[0].number, 1);
        assert_eq!(s[23].number, 24);
        // Trial 2 of water pouring is on layout 1, in P03's order for trial 2.
        let order2 = &rows
            .iter()
            .find(|r| r.participant == "P03" && r.trial == 2)
            .unwrap()
            .order;
        let t2: Vec<Method> = s[4..8].iter().map(|t| t.method).collect();
        assert_eq!(&t2, order2);
        assert!(s[4..8].iter().all(|t| t.layout == 1 && t.trial == 2));
        assert_eq!(s[12].task, "book-storage");
        assert_eq!(
            schedule(&rows, "P99", &tasks()).unwrap_err(),
            ScheduleError::UnknownParticipant("P99".into())
        );
        let short = vec![StudyTask {
            name: "x".into(),
            layouts: vec![0],
        }];
        assert!(matches!(
            schedule(&rows, "P01", &short),
            Err(ScheduleError::Layouts { .. })
        ));
    }

    fn log(t: &ScheduledTrial, file: &str) -> LoggedTrial {
        LoggedTrial {
            file: file.into(),
            participant: t.participant.clone(),
            task: t.task.clone(),
            layout: t.layout,
            trial: Some(t.trial),
            method: t.method.to_string(),
            ended: true,
            skipped: None,
            repeated: false,
        }
    }

    #[test]
    fn progress_comes_from_the_logs_and_resumes_at_the_first_unsettled_trial() {
        let rows = plan(&methods(), 4, 3);
        let s = schedule(&rows, "P01", &tasks()).unwrap();
        let mut logs = vec![log(&s[0], "a"), log(&s[1], "b")];
        // The third was interrupted by a crash.
        logs.push(LoggedTrial {
            ended: false,
            ..log(&s[2], "c")
        });
        // The fourth was skipped.
        logs.push(LoggedTrial {
            ended: false,
            skipped: Some("participant tired".into()),
            ..log(&s[3], "d")
        });
        let p = progress(&s, &logs);
        assert!(matches!(p[0], TrialStatus::Done { .. }));
        assert_eq!(p[2], TrialStatus::Interrupted { file: "c".into() });
        assert!(matches!(p[3], TrialStatus::Skipped { .. }));
        assert_eq!(p[4], TrialStatus::Pending);
        assert_eq!(next(&p), Some(2));
        // The interrupted trial is marked repeated and run again.
        logs[2].repeated = true;
        logs.push(log(&s[2], "e"));
        let p = progress(&s, &logs);
        assert_eq!(p[2], TrialStatus::Done { file: "e".into() });
        assert_eq!(next(&p), Some(4));
        // A finished trial repeated by the experimenter is pending until the repeat ends.
        logs[0].repeated = true;
        assert_eq!(progress(&s, &logs)[0], TrialStatus::Pending);
        assert_eq!(next(&progress(&s, &logs)), Some(0));
    }
}
