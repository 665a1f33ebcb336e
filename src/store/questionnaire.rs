//! Writing a questionnaire file (its format is `core::questionnaire`'s): one JSON line per
//! record, synced as each answer is given, in a file that never replaces another.

use crate::core::questionnaire::{Label, QuestionnaireRecord, SCHEMA};
use std::io::Write;
use std::path::{Path, PathBuf};

/// An open questionnaire file: each record is one whole line, flushed and synced at once.
pub struct QuestionnaireLog {
    file: std::fs::File,
    path: PathBuf,
}

impl QuestionnaireLog {
    /// Creates `questionnaire-<task>-<stamp>.jsonl` in `dir` (never replacing a file) and writes
    /// its start line.
    pub fn create(
        dir: &Path,
        participant: &str,
        task: &str,
        started: &str,
        labels: &[Label],
    ) -> std::io::Result<QuestionnaireLog> {
        std::fs::create_dir_all(dir)?;
        let stamp: String = started
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let mut n = 0;
        let (file, path) = loop {
            let name = if n == 0 {
                format!("questionnaire-{task}-{stamp}.jsonl")
            } else {
                format!("questionnaire-{task}-{stamp}-{n}.jsonl")
            };
            let path = dir.join(name);
            match std::fs::OpenOptions::new()
                .append(true)
                .create_new(true)
                .open(&path)
            {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
                Err(e) => return Err(e),
            }
        };
        let mut log = QuestionnaireLog { file, path };
        log.write(&QuestionnaireRecord::QuestionnaireStart {
            schema: SCHEMA,
            participant: participant.to_string(),
            task: task.to_string(),
            started: started.to_string(),
            labels: labels.to_vec(),
        })?;
        Ok(log)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn write(&mut self, record: &QuestionnaireRecord) -> std::io::Result<()> {
        let mut line = serde_json::to_string(record).map_err(std::io::Error::other)?;
        line.push('\n');
        self.file.write_all(line.as_bytes())?;
        self.file.sync_data()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::questionnaire::{Questionnaire, labels};

    fn methods(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_written_questionnaire_reads_back_with_the_last_answer_per_question() {
        let dir = tempfile::tempdir().unwrap();
        let l = labels(&methods(&["lams", "grouped"]));
        let mut log = QuestionnaireLog::create(
            dir.path(),
            "P01",
            "water-pouring",
            "2026-12-16T07:00:00Z",
            &l,
        )
        .unwrap();
        for (question, method) in [(1, "lams"), (2, "grouped"), (1, "grouped")] {
            log.write(&QuestionnaireRecord::Answer {
                question,
                label: "x".into(),
                method: method.into(),
            })
            .unwrap();
        }
        log.write(&QuestionnaireRecord::Comment {
            text: "the first felt faster".into(),
        })
        .unwrap();
        let path = log.path().to_path_buf();
        drop(log);
        let text = std::fs::read_to_string(&path).unwrap();
        // A crash in the middle of the next line.
        let torn = format!("{text}{{\"event\":\"ans");
        let q = Questionnaire::parse(&path, &torn).unwrap();
        assert_eq!(q.participant, "P01");
        assert_eq!(
            q.answers,
            [(1, "grouped".to_string()), (2, "grouped".to_string())]
        );
        assert_eq!(q.comment.as_deref(), Some("the first felt faster"));
        assert!(!q.complete);
        // A second file for the same moment never replaces the first.
        let again = QuestionnaireLog::create(
            dir.path(),
            "P01",
            "water-pouring",
            "2026-12-16T07:00:00Z",
            &l,
        )
        .unwrap();
        assert_ne!(again.path(), path);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
    }
}
