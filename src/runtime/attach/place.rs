//! Where a session's socket is, and who may use it. The socket (`NAME.sock`, 0600) and a lock
//! file (`NAME.lock`, held while the session runs) are in a directory only its owner may enter
//! (0700): `$XDG_RUNTIME_DIR/lams/`, else `$XDG_STATE_HOME/lams/run/`
//! (`~/.local/state/lams/run/` when that is unset), else `/tmp/lams-<uid>/`.
//! Anything there owned by another user, or open to others, is refused, never used or fixed.
//!
//! Whose files are ours is read from the file system, not from libc: the user is the owner of
//! a file this process creates.

use std::fs::Metadata;
use std::os::unix::fs::{DirBuilderExt, FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The socket's name when none is given.
pub const DEFAULT_NAME: &str = "lams";

/// The longest path a Unix socket address holds (Linux: 108 bytes with the closing NUL).
const MAX_SOCKET_PATH: usize = 107;

/// Where a session of one name keeps its socket.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// The private directory.
    pub dir: PathBuf,
    pub name: String,
    /// Why this is not `$XDG_RUNTIME_DIR/lams/`, when it is not (to tell the user).
    pub fallback: Option<String>,
}

/// Why a place cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PlaceError {
    #[error(
        "{0:?} is no session name: use letters, digits, '-', '_' and '.', not first, at most 64"
    )]
    BadName(String),
    #[error("cannot tell which user runs lams (no file can be made in the temp dir): {0}")]
    User(std::io::Error),
    #[error(
        "{path} belongs to user {owner}, not to you (user {user}): lams will not use it; \
         choose another place (XDG_RUNTIME_DIR) or name (--socket)"
    )]
    NotOwned {
        path: PathBuf,
        owner: u32,
        user: u32,
    },
    #[error(
        "{path} is open to other users (mode {mode:o}); lams uses only a private one: \
         `chmod {want:o} {path}`, or remove it"
    )]
    TooOpen { path: PathBuf, mode: u32, want: u32 },
    #[error("{path} is not a {want}; remove it or choose another name (--socket)")]
    WrongKind { path: PathBuf, want: &'static str },
    #[error(
        "the socket path {path} is too long for a Unix socket ({len} bytes, at most {MAX_SOCKET_PATH})"
    )]
    TooLong { path: PathBuf, len: usize },
    #[error(
        "a session already runs on {socket}: attach to it with `lams attach`, or give this one \
         another name with --socket"
    )]
    AlreadyRunning { socket: PathBuf },
    #[error("no session runs here: no socket at {}", looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" or "))]
    NoSession { looked: Vec<PathBuf> },
    /// A place to look was not this user's to enter (XDG_RUNTIME_DIR pointing at another
    /// user's folder): said as it is, without guessing whether a session runs there.
    #[error(
        "cannot look into {}: permission denied (it is not yours to enter; is XDG_RUNTIME_DIR \
         another user's?). A console attaches only as the user who started the session: \
         log in as that user, or leave XDG_RUNTIME_DIR as your login set it",
        dir.display()
    )]
    NoAccess { dir: PathBuf },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl PlaceError {
    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PlaceError + '_ {
        move |source| PlaceError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Who owns a file and who else may use it: the part of its metadata the checks read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Access {
    pub owner: u32,
    /// The permission bits.
    pub mode: u32,
}

impl From<&Metadata> for Access {
    fn from(m: &Metadata) -> Access {
        Access {
            owner: m.uid(),
            mode: m.permissions().mode() & 0o7777,
        }
    }
}

/// The file at `path`, with `access`, may be used by `user`: it is theirs and nobody else's
/// (no group or other permission bits; `want` is the mode to suggest).
pub fn check(path: &Path, access: Access, user: u32, want: u32) -> Result<(), PlaceError> {
    if access.owner != user {
        return Err(PlaceError::NotOwned {
            path: path.to_path_buf(),
            owner: access.owner,
            user,
        });
    }
    if access.mode & 0o077 != 0 {
        return Err(PlaceError::TooOpen {
            path: path.to_path_buf(),
            mode: access.mode,
            want,
        });
    }
    Ok(())
}

/// The user this process runs as: the owner of a file it makes.
pub fn current_user() -> Result<u32, PlaceError> {
    let probe = tempfile::tempfile().map_err(PlaceError::User)?;
    Ok(probe.metadata().map_err(PlaceError::User)?.uid())
}

impl Place {
    /// `NAME.sock` in `dir`.
    pub fn in_dir(dir: impl Into<PathBuf>, name: &str) -> Result<Place, PlaceError> {
        let valid = !name.is_empty()
            && name.len() <= 64
            && !name.starts_with('.')
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
        if !valid {
            return Err(PlaceError::BadName(name.to_string()));
        }
        Ok(Place {
            dir: dir.into(),
            name: name.to_string(),
            fallback: None,
        })
    }

    /// The places a session named `name` may be, the one `lams run` takes first:
    /// `$XDG_RUNTIME_DIR/lams/`, then the state dir's `run/`, then `/tmp/lams-<uid>/`.
    pub fn candidates(name: &str) -> Result<Vec<Place>, PlaceError> {
        let mut places = Vec::new();
        let runtime = std::env::var_os("XDG_RUNTIME_DIR")
            .map(PathBuf::from)
            .filter(|p| p.is_absolute());
        if let Some(dir) = &runtime {
            places.push(Place::in_dir(dir.join("lams"), name)?);
        }
        let why = if runtime.is_some() {
            "it is not where $XDG_RUNTIME_DIR is"
        } else {
            "$XDG_RUNTIME_DIR is not set"
        };
        let fallback = |dir: PathBuf| -> Result<Place, PlaceError> {
            Ok(Place {
                fallback: Some(why.to_string()),
                ..Place::in_dir(dir, name)?
            })
        };
        if let Some(state) = crate::store::config::state_dir() {
            places.push(fallback(state.join("run"))?);
        }
        places.push(fallback(PathBuf::from(format!(
            "/tmp/lams-{}",
            current_user()?
        )))?);
        Ok(places)
    }

    /// Where `lams run` makes the socket named `name`: the first candidate whose path a Unix
    /// socket holds (a deep home folder may not).
    pub fn for_session(name: &str) -> Result<Place, PlaceError> {
        let mut places = Place::candidates(name)?;
        let fits = places
            .iter()
            .position(|p| p.socket().as_os_str().len() <= MAX_SOCKET_PATH)
            .unwrap_or(0);
        Ok(places.swap_remove(fits))
    }

    /// Where the running session named `name` is: the first place with its socket.
    pub fn find(name: &str) -> Result<Place, PlaceError> {
        Place::first_with_socket(Place::candidates(name)?, |p| {
            p.symlink_metadata().map(|_| ())
        })
    }

    /// The first of `places` whose socket `stat` finds. None found, a place that could not be
    /// entered (permission denied) is the cause told, not "no session": whether a session runs
    /// in a folder this user may not enter is its owner's to know.
    fn first_with_socket(
        places: Vec<Place>,
        stat: impl Fn(&Path) -> std::io::Result<()>,
    ) -> Result<Place, PlaceError> {
        let looked: Vec<PathBuf> = places.iter().map(Place::socket).collect();
        let mut denied = None;
        for place in places {
            match stat(&place.socket()) {
                Ok(()) => return Ok(place),
                Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
                    denied.get_or_insert(place.dir);
                }
                Err(_) => {}
            }
        }
        Err(match denied {
            Some(dir) => PlaceError::NoAccess { dir },
            None => PlaceError::NoSession { looked },
        })
    }

    pub fn socket(&self) -> PathBuf {
        self.dir.join(format!("{}.sock", self.name))
    }

    pub fn lock(&self) -> PathBuf {
        self.dir.join(format!("{}.lock", self.name))
    }

    /// The directory, made (0700) if missing, and checked: a directory, `user`'s, private.
    pub fn prepare_dir(&self, user: u32) -> Result<(), PlaceError> {
        let dir = &self.dir;
        match dir.symlink_metadata() {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if let Some(parent) = dir.parent() {
                    std::fs::create_dir_all(parent).map_err(PlaceError::io(parent))?;
                }
                match std::fs::DirBuilder::new().mode(0o700).create(dir) {
                    Ok(()) => {}
                    // Made meanwhile by someone: checked below like any other.
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                    Err(e) => return Err(PlaceError::io(dir)(e)),
                }
            }
            Err(e) => return Err(PlaceError::io(dir)(e)),
        }
        self.check_dir(user)
    }

    /// The directory, as it is: a directory, `user`'s, private.
    pub fn check_dir(&self, user: u32) -> Result<(), PlaceError> {
        let dir = &self.dir;
        let meta = dir.symlink_metadata().map_err(PlaceError::io(dir))?;
        if !meta.file_type().is_dir() {
            return Err(PlaceError::WrongKind {
                path: dir.clone(),
                want: "directory",
            });
        }
        check(dir, Access::from(&meta), user, 0o700)
    }

    /// The socket, if there is a file at its path: a socket, `user`'s, private.
    pub fn check_socket(&self, user: u32) -> Result<bool, PlaceError> {
        let socket = self.socket();
        let len = socket.as_os_str().len();
        if len > MAX_SOCKET_PATH {
            return Err(PlaceError::TooLong { path: socket, len });
        }
        let meta = match socket.symlink_metadata() {
            Ok(meta) => meta,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
            Err(e) => return Err(PlaceError::io(&socket)(e)),
        };
        if !meta.file_type().is_socket() {
            return Err(PlaceError::WrongKind {
                path: socket,
                want: "socket",
            });
        }
        check(&socket, Access::from(&meta), user, 0o600)?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ME: u32 = 1000;

    #[test]
    fn only_a_file_of_ones_own_that_nobody_else_may_use_passes() {
        let p = Path::new("/run/user/1000/lams");
        let mine = |mode| Access { owner: ME, mode };
        assert!(check(p, mine(0o700), ME, 0o700).is_ok());
        assert!(check(p, mine(0o600), ME, 0o600).is_ok());
        for mode in [0o750, 0o705, 0o777, 0o710, 0o640, 0o604] {
            let e = check(p, mine(mode), ME, 0o700).unwrap_err();
            assert!(matches!(e, PlaceError::TooOpen { .. }), "{mode:o}: {e}");
            assert!(e.to_string().contains("chmod 700"), "{e}");
        }
        let theirs = Access {
            owner: 1001,
            mode: 0o700,
        };
        let e = check(p, theirs, ME, 0o700).unwrap_err();
        assert!(
            matches!(
                e,
                PlaceError::NotOwned {
                    owner: 1001,
                    user: ME,
                    ..
                }
            ),
            "{e}"
        );
        // Root's files are someone else's to any other user.
        let root = Access {
            owner: 0,
            mode: 0o700,
        };
        assert!(check(p, root, ME, 0o700).is_err());
    }

    /// Another user's XDG_RUNTIME_DIR: the cause is told (permission denied), not "no session
    /// runs here", and nothing more (no owner, no guess whether a session runs there).
    #[test]
    fn a_place_that_cannot_be_entered_is_said_so_and_no_more() {
        use std::io::{Error, ErrorKind};
        let theirs = Place::in_dir("/run/user/1000/lams", "lams").unwrap();
        let mine = Place::in_dir("/home/me/.local/state/lams/run", "lams").unwrap();
        let stat = |p: &Path| {
            Err(Error::from(if p.starts_with("/run/user/1000") {
                ErrorKind::PermissionDenied
            } else {
                ErrorKind::NotFound
            }))
        };
        let e = Place::first_with_socket(vec![theirs.clone(), mine.clone()], stat).unwrap_err();
        assert!(matches!(e, PlaceError::NoAccess { .. }), "{e}");
        let said = e.to_string();
        assert!(
            said.starts_with("cannot look into /run/user/1000/lams: permission denied"),
            "{said}"
        );
        assert!(
            !said.contains("no session") && !said.contains("1001"),
            "{said}"
        );
        // A session of one's own in a later place is still found.
        let found = Place::first_with_socket(vec![theirs.clone(), mine.clone()], |p: &Path| {
            if p.starts_with("/home/me") {
                Ok(())
            } else {
                stat(p)
            }
        })
        .unwrap();
        assert_eq!(found, mine);
        // Nothing denied and nothing found: no session.
        let none = Place::first_with_socket(vec![mine], stat).unwrap_err();
        assert!(matches!(none, PlaceError::NoSession { .. }), "{none}");
    }

    #[test]
    fn a_session_name_is_a_plain_file_name() {
        for bad in ["", "..", ".hidden", "a/b", "a b", &"x".repeat(65)] {
            assert!(
                matches!(Place::in_dir("/tmp", bad), Err(PlaceError::BadName(_))),
                "{bad:?}"
            );
        }
        let p = Place::in_dir("/run/user/1000/lams", "bench-2").unwrap();
        assert_eq!(p.socket(), Path::new("/run/user/1000/lams/bench-2.sock"));
        assert_eq!(p.lock(), Path::new("/run/user/1000/lams/bench-2.lock"));
    }

    #[test]
    fn the_dir_is_made_private_and_an_open_one_is_refused() {
        let base = tempfile::tempdir().unwrap();
        let me = current_user().unwrap();
        let place = Place::in_dir(base.path().join("nested/lams"), "lams").unwrap();
        place.prepare_dir(me).unwrap();
        let mode = place.dir.metadata().unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert!(matches!(
            place.prepare_dir(me),
            Err(PlaceError::TooOpen { mode: 0o755, .. })
        ));
        // Someone else's user id: not ours.
        std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        assert!(matches!(
            place.prepare_dir(me + 1),
            Err(PlaceError::NotOwned { .. })
        ));
        // A file where the directory should be.
        let file = Place::in_dir(base.path().join("nested/lams/lams.lock"), "x").unwrap();
        std::fs::write(file.dir.clone(), "").unwrap();
        assert!(matches!(
            file.prepare_dir(me),
            Err(PlaceError::WrongKind { .. })
        ));
    }
}
