//! Session logs: one JSONL file per trial, append-only, one whole line per event, flushed as it
//! is written, so a crash loses at most the event being written. The first line says what the
//! trial was; prompts are stored once, by hash.

use crate::core::prompt::Prompt;
use crate::session::LogRecord;
use serde::Serialize;
use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bumped when the format changes in a way readers must know.
pub const SCHEMA: u32 = 1;

/// What the first line of a log says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogHeader {
    pub participant: String,
    pub task: String,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: String,
}

#[derive(Serialize)]
struct Start<'a> {
    event: &'static str,
    schema: u32,
    #[serde(flatten)]
    header: &'a LogHeader,
    started: String,
    lams_version: &'static str,
}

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

fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

impl SessionLog {
    /// Creates `<dir>/<participant>/<task>/<method>-trial<N>-<time>.jsonl` and writes its first
    /// line. An existing file is never written over.
    pub fn create(dir: &Path, header: &LogHeader) -> std::io::Result<SessionLog> {
        let started = now_unix();
        let stamp: String = rfc3339(started)
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let trial = header
            .trial
            .map_or("notrial".to_string(), |t| format!("trial{t}"));
        let folder = dir
            .join(super::path_component(&header.participant))
            .join(super::path_component(&header.task));
        std::fs::create_dir_all(&folder)?;
        let base = format!("{}-{trial}-{stamp}", super::path_component(&header.method));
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
        log.line(&Start {
            event: "log-start",
            schema: SCHEMA,
            header,
            started: rfc3339(started),
            lams_version: env!("CARGO_PKG_VERSION"),
        })?;
        Ok(log)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one whole line and flushes it.
    fn line(&mut self, value: &impl Serialize) -> std::io::Result<()> {
        let mut bytes = serde_json::to_vec(value).map_err(std::io::Error::other)?;
        bytes.push(b'\n');
        self.file.write_all(&bytes)?;
        self.file.flush()
    }

    pub fn record(&mut self, record: &LogRecord) -> std::io::Result<()> {
        self.line(record)
    }

    /// Stores a prompt the first time its hash is seen.
    pub fn prompt(&mut self, at_ms: u64, prompt: &Prompt) -> std::io::Result<()> {
        let hash = prompt.hash();
        if !self.prompts.insert(hash) {
            return Ok(());
        }
        self.line(&PromptLine {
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
    fn a_log_starts_with_its_header_stores_prompts_once_and_never_overwrites() {
        let dir = tempfile::tempdir().unwrap();
        let header = LogHeader {
            participant: "P03".into(),
            task: "water-pouring".into(),
            layout: 1,
            trial: Some(2),
            method: "lams".into(),
        };
        let mut log = SessionLog::create(dir.path(), &header).unwrap();
        let p = Prompt {
            system: "s".into(),
            user: "u".into(),
        };
        log.prompt(5, &p).unwrap();
        log.prompt(9, &p).unwrap();
        log.record(&LogRecord::Notice {
            at_ms: 10,
            message: "hello".into(),
        })
        .unwrap();
        let text = std::fs::read_to_string(log.path()).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0]["event"], "log-start");
        assert_eq!(lines[0]["schema"], 1);
        assert_eq!(lines[0]["participant"], "P03");
        assert_eq!(lines[0]["trial"], 2);
        assert_eq!(lines[1]["event"], "prompt");
        assert_eq!(lines[2]["event"], "notice");
        assert!(log.path().starts_with(dir.path().join("P03/water-pouring")));
        // A second log of the same trial in the same second gets its own file.
        let other = SessionLog::create(dir.path(), &header).unwrap();
        assert_ne!(other.path(), log.path());
    }
}
