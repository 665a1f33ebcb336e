//! Session logs: one JSONL file per trial, append-only, one whole line per event, flushed as it
//! is written, so a crash loses at most the event being written. The first line says what the
//! trial was; prompts are stored once, by hash. What the records are is the session's schema
//! (`session::record`); this file writes any serializable record.

use crate::core::prompt::Prompt;
use serde::Serialize;
use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Serialize)]
struct PromptLine<'a> {
    event: &'static str,
    at_ms: u64,
    hash: String,
    system: &'a str,
    user: &'a str,
}

pub struct SessionLog {
    file: File,
    path: PathBuf,
    prompts: HashSet<u64>,
}

/// `2026-12-13T06:00:00Z` for a time since the Unix epoch (UTC, seconds).
pub fn rfc3339(unix_secs: u64) -> String {
    let days = (unix_secs / 86_400) as i64;
    let rem = unix_secs % 86_400;
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Now, as RFC 3339 in UTC (whole seconds).
pub fn now_rfc3339() -> String {
    rfc3339(now_unix())
}

fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

impl SessionLog {
    /// Creates `<dir>/<folders…>/<stem>-<time>.jsonl` (for a trial's log: participant, task,
    /// `<method>-trial<N>`) and writes as its first line the record `start` makes of the
    /// creation time (RFC 3339). An existing file is never written over.
    pub fn create<R: Serialize>(
        dir: &Path,
        folders: [&str; 2],
        stem: &str,
        start: impl FnOnce(String) -> R,
    ) -> std::io::Result<SessionLog> {
        let started = now_unix();
        let stamp: String = rfc3339(started)
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let folder = folders.iter().fold(dir.to_path_buf(), |f, name| {
            f.join(super::path_component(name))
        });
        std::fs::create_dir_all(&folder)?;
        let base = format!("{}-{stamp}", super::path_component(stem));
        let mut n = 0;
        let (file, path) = loop {
            let name = if n == 0 {
                format!("{base}.jsonl")
            } else {
                format!("{base}-{n}.jsonl")
            };
            let path = folder.join(name);
            match OpenOptions::new().append(true).create_new(true).open(&path) {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 100 => n += 1,
                Err(e) => return Err(e),
            }
        };
        let mut log = SessionLog {
            file,
            path,
            prompts: HashSet::new(),
        };
        log.record(&start(rfc3339(started)))?;
        Ok(log)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one record as one whole line and flushes it.
    pub fn record(&mut self, record: &impl Serialize) -> std::io::Result<()> {
        let mut bytes = serde_json::to_vec(record).map_err(std::io::Error::other)?;
        bytes.push(b'\n');
        self.file.write_all(&bytes)?;
        self.file.flush()
    }

    /// Stores a prompt the first time its hash is seen.
    pub fn prompt(&mut self, at_ms: u64, prompt: &Prompt) -> std::io::Result<()> {
        let hash = prompt.hash();
        if !self.prompts.insert(hash) {
            return Ok(());
        }
        self.record(&PromptLine {
            event: "prompt",
            at_ms,
            hash: format!("{hash:016x}"),
            system: &prompt.system,
            user: &prompt.user,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_utc_rfc3339() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339(1_797_138_000), "2026-12-13T05:00:00Z");
    }

    #[test]
    fn a_log_starts_with_its_first_record_stores_prompts_once_and_never_overwrites() {
        let dir = tempfile::tempdir().unwrap();
        let start = |started: String| serde_json::json!({"event": "log-start", "participant": "P03", "started": started});
        let folders = ["P03", "water-pouring"];
        let mut log = SessionLog::create(dir.path(), folders, "lams-trial2", start).unwrap();
        let p = Prompt {
            system: "s".into(),
            user: "u".into(),
        };
        log.prompt(5, &p).unwrap();
        log.prompt(9, &p).unwrap();
        log.record(&serde_json::json!({"event": "notice", "at_ms": 10}))
            .unwrap();
        let text = std::fs::read_to_string(log.path()).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0]["event"], "log-start");
        assert_eq!(lines[0]["participant"], "P03");
        assert!(lines[0]["started"].as_str().unwrap().ends_with('Z'));
        assert_eq!(lines[1]["event"], "prompt");
        assert_eq!(lines[2]["event"], "notice");
        assert!(log.path().starts_with(dir.path().join("P03/water-pouring")));
        let name = log.path().file_name().unwrap().to_string_lossy();
        assert!(name.starts_with("lams-trial2-"), "{name}");
        // A second log of the same trial in the same second gets its own file.
        let other = SessionLog::create(dir.path(), folders, "lams-trial2", start).unwrap();
        assert_ne!(other.path(), log.path());
    }
}
