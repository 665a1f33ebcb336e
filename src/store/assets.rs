//! Built-in files with user overrides: tasks, themes and prompt templates ship inside the
//! binary, and a file of the same name in a folder of the config dir
//! (`<config dir>/<kind>/<name>.<ext>`) replaces one or adds to them. One loader, so every
//! kind is looked up, listed and reported the same way.

use crate::core::prompt::{self, PromptError, Prompts};
use std::borrow::Cow;
use std::io;
use std::path::{Path, PathBuf};

/// One kind of asset: its folder, its files' extension and what is built in.
#[derive(Debug, Clone, Copy)]
pub struct Assets {
    /// The folder of the user's files in the config dir (as of the built-ins in the
    /// repository), e.g. "tasks".
    pub kind: &'static str,
    /// The files' extension, without the dot, e.g. "toml".
    pub ext: &'static str,
    /// The built-ins, name (the file name without the extension) and text, in the order they
    /// are listed to the user.
    pub builtin: &'static [(&'static str, &'static str)],
}

/// Where an asset's text came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// Embedded in the binary.
    Builtin,
    /// Read from this file.
    File(PathBuf),
}

/// The text of one asset and where it came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Asset {
    pub name: String,
    pub text: Cow<'static, str>,
    pub origin: Origin,
}

/// A file that is there but cannot be read. Each kind reports it in its own words; an
/// unreadable override is an error, never a silent fall-back to the built-in.
#[derive(Debug, thiserror::Error)]
#[error("cannot read {}: {source}", path.display())]
pub struct ReadError {
    pub path: PathBuf,
    #[source]
    pub source: io::Error,
}

/// The prompt templates: `prompts/*.md`, overridable from `<config dir>/prompts/`.
pub const PROMPTS: Assets = Assets {
    kind: "prompts",
    ext: prompt::TEMPLATE_EXT,
    builtin: &prompt::TEMPLATES,
};

impl Assets {
    /// The built-in names, in their order.
    pub fn names(&self) -> impl Iterator<Item = &'static str> + use<> {
        self.builtin.iter().map(|(name, _)| *name)
    }

    /// The text of the built-in `name`.
    pub fn builtin(&self, name: &str) -> Option<&'static str> {
        self.builtin
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| *text)
    }

    /// The folder of the user's files: `<config_dir>/<kind>`.
    pub fn dir(&self, config_dir: &Path) -> PathBuf {
        config_dir.join(self.kind)
    }

    /// The user file that would stand for `name`; `None` without a config dir, or when the
    /// name is not a plain file name, so a name can never reach outside the folder.
    pub fn user_path(&self, name: &str, config_dir: Option<&Path>) -> Option<PathBuf> {
        let dir = config_dir.filter(|_| is_plain_name(name))?;
        Some(self.dir(dir).join(format!("{name}.{}", self.ext)))
    }

    /// The user's file for `name` if there is one, else the built-in of that name, else
    /// `None`.
    pub fn find(&self, name: &str, config_dir: Option<&Path>) -> Result<Option<Asset>, ReadError> {
        if let Some(path) = self.user_path(name, config_dir)
            && let Some(asset) = read_if_present(&path, name)?
        {
            return Ok(Some(asset));
        }
        Ok(self.builtin(name).map(|text| Asset {
            name: name.to_owned(),
            text: Cow::Borrowed(text),
            origin: Origin::Builtin,
        }))
    }

    /// Only the user's file for `name`, if there is one.
    pub fn find_file(
        &self,
        name: &str,
        config_dir: Option<&Path>,
    ) -> Result<Option<Asset>, ReadError> {
        match self.user_path(name, config_dir) {
            Some(path) => read_if_present(&path, name),
            None => Ok(None),
        }
    }

    /// The names of the user's files in `<config_dir>/<kind>`, sorted; none when the folder
    /// is missing or unreadable.
    pub fn user_names(&self, config_dir: &Path) -> Vec<String> {
        let Ok(entries) = std::fs::read_dir(self.dir(config_dir)) else {
            return Vec::new();
        };
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let path = e.path();
                let ours = path.extension().is_some_and(|x| x == self.ext);
                let stem = path.file_stem()?.to_str()?.to_owned();
                ours.then_some(stem)
            })
            .collect();
        names.sort();
        names
    }
}

/// Reads the file at `path`, whatever its folder; the asset is named after the file's stem.
pub fn read(path: &Path) -> Result<Asset, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError {
        path: path.to_path_buf(),
        source,
    })?;
    let name = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    Ok(Asset {
        name,
        text: Cow::Owned(text),
        origin: Origin::File(path.to_path_buf()),
    })
}

/// `None` when there is no such file: then the built-in stands.
fn read_if_present(path: &Path, name: &str) -> Result<Option<Asset>, ReadError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(Asset {
            name: name.to_owned(),
            text: Cow::Owned(text),
            origin: Origin::File(path.to_path_buf()),
        })),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(ReadError {
            path: path.to_path_buf(),
            source,
        }),
    }
}

/// A name that is one plain file name: ASCII letters, digits, '-' and '_', not empty.
pub fn is_plain_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl Prompts {
    /// The templates of prompt set `set`: the default's, replaced by the set's own (built in,
    /// or `<config_dir>/profiles/<set>/<name>.md`), then by `<config_dir>/prompts/<name>.md`
    /// where that file exists; checked, so a broken one fails at start-up. A set that is
    /// neither built in nor a folder there is an error.
    pub fn load(config_dir: Option<&Path>, set: &str) -> Result<Prompts, PromptError> {
        let read = |e: ReadError| PromptError::Read {
            path: e.path.display().to_string(),
            source: e.source,
        };
        let builtin_set = prompt::builtin_set(set);
        let set_assets =
            |dir: &Path| is_plain_name(set) && dir.join(PROFILES_KIND).join(set).is_dir();
        let user_set = config_dir.filter(|d| set != prompt::DEFAULT_SET && set_assets(d));
        if builtin_set.is_none() && user_set.is_none() {
            let mut known: Vec<String> = std::iter::once(prompt::DEFAULT_SET)
                .chain(prompt::BUILTIN_SETS.iter().map(|(n, _)| *n))
                .map(str::to_string)
                .collect();
            if let Some(dir) = config_dir
                && let Ok(entries) = std::fs::read_dir(dir.join(PROFILES_KIND))
            {
                let mut user: Vec<String> = entries
                    .filter_map(|e| e.ok())
                    .filter(|e| e.path().is_dir())
                    .filter_map(|e| e.file_name().to_str().map(str::to_string))
                    .collect();
                user.sort();
                known.extend(user);
            }
            return Err(PromptError::UnknownSet {
                set: set.to_string(),
                known: known.join(", "),
            });
        }
        let mut overrides: Vec<(&'static str, String)> = builtin_set
            .unwrap_or(&[])
            .iter()
            .map(|(n, t)| (*n, t.to_string()))
            .collect();
        for name in PROMPTS.names() {
            if let Some(dir) = user_set {
                let path = dir
                    .join(PROFILES_KIND)
                    .join(set)
                    .join(format!("{name}.{}", PROMPTS.ext));
                if let Some(asset) = read_if_present(&path, name).map_err(read)? {
                    overrides.push((name, asset.text.into_owned()));
                }
            }
            if let Some(asset) = PROMPTS.find_file(name, config_dir).map_err(read)? {
                overrides.push((name, asset.text.into_owned()));
            }
        }
        Prompts::with_overrides(overrides)
    }
}

/// The folder of profiles (and their prompt sets) in the config dir.
const PROFILES_KIND: &str = "profiles";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::PitchConvention;
    use crate::core::grounding::{GroundingConfig, Style};

    const FRUIT: Assets = Assets {
        kind: "fruit",
        ext: "toml",
        builtin: &[("apple", "built-in apple"), ("pear", "built-in pear")],
    };

    #[test]
    fn a_user_file_overrides_its_builtin_and_others_are_added() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(FRUIT.names().collect::<Vec<_>>(), ["apple", "pear"]);
        let apple = FRUIT.find("apple", Some(dir.path())).unwrap().unwrap();
        assert_eq!(
            (apple.text.as_ref(), apple.origin),
            ("built-in apple", Origin::Builtin)
        );
        assert!(FRUIT.find("plum", Some(dir.path())).unwrap().is_none());
        assert!(FRUIT.user_names(dir.path()).is_empty());

        std::fs::create_dir(dir.path().join("fruit")).unwrap();
        std::fs::write(dir.path().join("fruit/apple.toml"), "our apple").unwrap();
        std::fs::write(dir.path().join("fruit/plum.toml"), "our plum").unwrap();
        std::fs::write(dir.path().join("fruit/notes.txt"), "not a fruit").unwrap();
        let apple = FRUIT.find("apple", Some(dir.path())).unwrap().unwrap();
        assert_eq!(apple.text, "our apple");
        assert_eq!(
            apple.origin,
            Origin::File(dir.path().join("fruit/apple.toml"))
        );
        assert_eq!(
            FRUIT.find("plum", Some(dir.path())).unwrap().unwrap().text,
            "our plum"
        );
        // Without a config dir only the built-ins count.
        assert_eq!(
            FRUIT.find("apple", None).unwrap().unwrap().text,
            "built-in apple"
        );
        assert!(FRUIT.find_file("pear", Some(dir.path())).unwrap().is_none());
        assert_eq!(FRUIT.user_names(dir.path()), ["apple", "plum"]);
    }

    #[test]
    fn names_never_leave_the_folder_and_unreadable_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("secret.toml"), "secret").unwrap();
        for name in ["../secret", "a/b", "", "apple.toml"] {
            assert_eq!(FRUIT.user_path(name, Some(dir.path())), None, "{name}");
            assert!(
                FRUIT.find(name, Some(dir.path())).unwrap().is_none(),
                "{name}"
            );
        }
        // A folder where the file should be is there but cannot be read.
        std::fs::create_dir_all(dir.path().join("fruit/apple.toml")).unwrap();
        let e = FRUIT.find("apple", Some(dir.path())).unwrap_err();
        assert_eq!(e.path, dir.path().join("fruit/apple.toml"));
        assert!(read(&dir.path().join("nothing.toml")).is_err());
    }

    #[test]
    fn overrides_replace_templates_by_name_and_bad_ones_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("prompts")).unwrap();
        std::fs::write(
            dir.path().join("prompts/rules-header.md"),
            "House rules:\n{{rules}}\n",
        )
        .unwrap();
        let p = Prompts::load(Some(dir.path()), "default").unwrap();
        let pred = p
            .prediction(
                Style::Phrases,
                &GroundingConfig::default(),
                PitchConvention::default(),
                &["R".into()],
                &[],
                "S",
            )
            .unwrap();
        assert!(pred.system.contains("House rules:\n1. R"));
        std::fs::write(
            dir.path().join("prompts/rules-header.md"),
            "Rules: {{rulez}}",
        )
        .unwrap();
        let e = Prompts::load(Some(dir.path()), "default")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rules-header.md") && e.contains("rulez") && e.contains("known here: rules"),
            "{e}"
        );
        std::fs::write(dir.path().join("prompts/rules-header.md"), "Rules: {{rules").unwrap();
        assert!(
            Prompts::load(Some(dir.path()), "default")
                .unwrap_err()
                .to_string()
                .contains("not closed")
        );
    }
}
