//! Rule and example files: one JSON file per participant and task, written atomically
//! (a temporary file in the same folder, then a rename), so a crash leaves the old file or the
//! new one, never half of one.

use crate::core::learning::Learning;
use crate::session::Method;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bumped when the file's shape changes.
pub const VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
struct LearningFile {
    version: u32,
    task: String,
    #[serde(flatten)]
    learning: Learning,
}

#[derive(Debug, thiserror::Error)]
pub enum LearningError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path} is not a valid rule file ({reason}); it was moved to {kept} and lams starts with no rules"
    )]
    Corrupt {
        path: PathBuf,
        reason: String,
        kept: PathBuf,
    },
    #[error("{path} is for task '{found}', not '{expected}'")]
    WrongTask {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path} has version {found}; this lams reads version {VERSION}")]
    Version { path: PathBuf, found: u32 },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where a participant's rules for a task live: `<data dir>/learning/<participant>/<task>.json`.
pub fn path(data_dir: &Path, participant: &str, task: &str) -> PathBuf {
    data_dir
        .join("learning")
        .join(super::path_component(participant))
        .join(format!("{}.json", super::path_component(task)))
}

/// Where a participant's learning for a task is kept for one method apart from the file of
/// [`path`]: `<data dir>/learning/<participant>/<task>_<method>.json`. A study's methods other
/// than LAMS keep theirs here, and so does every shadow method (`--shadow`), so nothing a
/// shadow method learns reaches the live method's file.
pub fn method_path(data_dir: &Path, participant: &str, task: &str, method: Method) -> PathBuf {
    path(data_dir, participant, &format!("{task}.{method}"))
}

/// Loads the learning saved at `path`; nothing saved yet is an empty one. A file that does not
/// parse is moved aside (never overwritten) and reported.
pub fn load(path: &Path, task: &str) -> Result<Learning, LearningError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Learning::default()),
        Err(source) => {
            return Err(LearningError::Read {
                path: path.into(),
                source,
            });
        }
    };
    match parse(path, &text, task) {
        Err(LearningError::Corrupt { path, reason, .. }) => {
            let kept = keep_aside(&path);
            Err(LearningError::Corrupt { path, reason, kept })
        }
        read => read,
    }
}

/// The learning in `text`, the file at `path` for task `task`. A file that does not parse is
/// [`LearningError::Corrupt`] kept where it is (`kept` is `path`: [`load`] moves it aside).
pub fn parse(path: &Path, text: &str, task: &str) -> Result<Learning, LearningError> {
    match serde_json::from_str::<LearningFile>(text) {
        Ok(f) if f.version != VERSION => Err(LearningError::Version {
            path: path.into(),
            found: f.version,
        }),
        Ok(f) if f.task != task => Err(LearningError::WrongTask {
            path: path.into(),
            found: f.task,
            expected: task.into(),
        }),
        Ok(f) => Ok(f.learning),
        Err(e) => Err(LearningError::Corrupt {
            path: path.into(),
            reason: e.to_string(),
            kept: path.into(),
        }),
    }
}

/// Moves a corrupt file to `<name>.json.corrupt-<unix seconds>[-k]`, never over an earlier
/// one. Returns where it went; if it could not be moved, the file stays where it is and the
/// path itself is returned (the caller then must not write there: `load` reports it).
fn keep_aside(path: &Path) -> PathBuf {
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    for k in 0..1000u32 {
        let suffix = if k == 0 {
            format!("json.corrupt-{stamp}")
        } else {
            format!("json.corrupt-{stamp}-{k}")
        };
        let kept = path.with_extension(suffix);
        if kept.exists() {
            continue;
        }
        if std::fs::rename(path, &kept).is_ok() {
            return kept;
        }
        break;
    }
    path.to_path_buf()
}

/// Writes `learning` atomically.
pub fn save(path: &Path, task: &str, learning: &Learning) -> Result<(), LearningError> {
    let err = |source| LearningError::Write {
        path: path.into(),
        source,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(err)?;
    let file = LearningFile {
        version: VERSION,
        task: task.into(),
        learning: learning.clone(),
    };
    let text = serde_json::to_vec_pretty(&file).map_err(|e| err(std::io::Error::other(e)))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(err)?;
    tmp.write_all(&text).map_err(err)?;
    tmp.write_all(b"\n").map_err(err)?;
    tmp.as_file().sync_all().map_err(err)?;
    tmp.persist(path).map_err(|e| err(e.error))?;
    // The rename itself survives a power cut only once the folder is synced; best effort,
    // since some file systems refuse to sync a directory.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::learning::Example;
    use crate::core::{Action, Direction};

    fn sample() -> Learning {
        Learning {
            examples: vec![Example {
                state: "Task: t\n".into(),
                grounded: None,
                corrections: vec![(Direction::Up, Action::PitchUp)],
            }],
            rules: vec!["Pitch up near the bottle.".into()],
        }
    }

    #[test]
    fn saved_learning_loads_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = path(dir.path(), "P03", "water-pouring");
        assert_eq!(load(&p, "water-pouring").unwrap(), Learning::default());
        save(&p, "water-pouring", &sample()).unwrap();
        assert_eq!(load(&p, "water-pouring").unwrap(), sample());
        assert!(p.ends_with("learning/P03/water-pouring.json"));
        // Another task's file is not taken for this one.
        assert!(matches!(
            load(&p, "book-storage"),
            Err(LearningError::WrongTask { .. })
        ));
    }

    #[test]
    fn a_corrupt_file_is_kept_aside_not_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let p = path(dir.path(), "P01", "water-pouring");
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(
            &p,
            "{\"version\": 1, \"task\": \"water-pouring\", \"rules\": [",
        )
        .unwrap();
        let e = load(&p, "water-pouring").unwrap_err();
        let LearningError::Corrupt { kept, .. } = &e else {
            panic!("{e}")
        };
        assert!(!p.exists());
        assert!(
            std::fs::read_to_string(kept)
                .unwrap()
                .contains("\"rules\": [")
        );
        assert!(e.to_string().contains("not a valid rule file"), "{e}");
    }

    #[test]
    fn a_method_of_its_own_keeps_its_learning_beside_the_tasks_file() {
        let p = method_path(Path::new("/data"), "P03", "water-pouring", Method::NumState);
        assert_eq!(
            p,
            Path::new("/data/learning/P03/water-pouring_num-state.json")
        );
        assert_ne!(p, path(Path::new("/data"), "P03", "water-pouring"));
    }

    #[test]
    fn participant_names_cannot_leave_the_folder() {
        let p = path(Path::new("/data"), "../../etc", "water-pouring");
        assert_eq!(p, Path::new("/data/learning/______etc/water-pouring.json"));
    }
}
