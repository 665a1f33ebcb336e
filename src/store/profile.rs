//! Profiles: named sets of settings that stand under the user's config, such as `paper` (the
//! study system as published) beside `default` (lams' own). A profile is data: a settings
//! table in `profiles/<name>.toml` (built in, or in `<config dir>/profiles/`), usually with a
//! prompt set of the same name in `profiles/<name>/`.
//!
//! Settings stack: lams' defaults, then the profile's `[settings]`, then the config file, then
//! the command line. A config file may therefore switch one row of a profile back. The profile
//! is one layer of that stack and knows nothing of the others: the config stacks them and
//! checks the result (`store::config`).

use super::assets::{Assets, Origin};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The profile a config without `profile = …` stands on.
pub const DEFAULT_PROFILE: &str = "default";

/// The built-in profiles: `profiles/<name>.toml`, overridable from `<config dir>/profiles/`.
pub const PROFILES: Assets = Assets {
    kind: "profiles",
    ext: "toml",
    builtin: &[
        ("default", include_str!("../../profiles/default.toml")),
        ("paper", include_str!("../../profiles/paper.toml")),
    ],
};

/// A profile file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    description: String,
    #[serde(default)]
    settings: toml::Table,
    /// Why each setting differs from lams' default, by its dotted key.
    #[serde(default)]
    notes: BTreeMap<String, String>,
}

/// A loaded profile (its settings are checked as a config's where the layers are stacked).
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub name: String,
    pub description: String,
    /// A config file's keys: what the profile sets.
    pub settings: toml::Table,
    pub notes: BTreeMap<String, String>,
    pub origin: Origin,
    /// Where it came from, for messages: the user's file, or `profiles/<name>.toml`.
    pub path: PathBuf,
    /// The file's text, so that a wrong setting can be named with its line.
    pub text: String,
}

/// Why a profile cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("unknown profile '{name}'; profiles: {known}")]
    Unknown { name: String, known: String },
    #[error(transparent)]
    Parse(#[from] super::TomlError),
    #[error("{path}: a profile cannot name another profile")]
    NamesAProfile { path: PathBuf },
}

impl Profile {
    /// The profile `name`: the user's `<config dir>/profiles/<name>.toml`, else the built-in.
    pub fn load(name: &str, config_dir: Option<&Path>) -> Result<Profile, ProfileError> {
        let asset = PROFILES
            .find(name, config_dir)
            .map_err(|e| ProfileError::Read {
                path: e.path,
                source: e.source,
            })?
            .ok_or_else(|| ProfileError::Unknown {
                name: name.to_string(),
                known: Profile::names(config_dir).join(", "),
            })?;
        let path = match &asset.origin {
            Origin::File(p) => p.clone(),
            Origin::Builtin => PathBuf::from(format!("profiles/{name}.toml")),
        };
        Profile::parse(name, asset.text.into_owned(), asset.origin, path)
    }

    /// The profile `name` in `text`, read from `origin`; `path` names it in errors.
    pub fn parse(
        name: &str,
        text: String,
        origin: Origin,
        path: PathBuf,
    ) -> Result<Profile, ProfileError> {
        let file: ProfileFile =
            toml::from_str(&text).map_err(|e| super::TomlError::new(&text, &path, &e))?;
        if file.settings.contains_key("profile") {
            return Err(ProfileError::NamesAProfile { path });
        }
        Ok(Profile {
            name: name.to_string(),
            description: file.description,
            settings: file.settings,
            notes: file.notes,
            origin,
            path,
            text,
        })
    }

    /// The built-in profiles, then the user's, each once, in that order.
    pub fn names(config_dir: Option<&Path>) -> Vec<String> {
        let mut names: Vec<String> = PROFILES.names().map(str::to_string).collect();
        if let Some(dir) = config_dir {
            for n in PROFILES.user_names(dir) {
                if !names.contains(&n) {
                    names.push(n);
                }
            }
        }
        names
    }

    /// The file it came from, for messages.
    pub fn source(&self) -> String {
        match &self.origin {
            Origin::File(p) => p.display().to_string(),
            Origin::Builtin => "built in".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_user_profile_is_found_by_name_and_may_not_name_another() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("profiles")).unwrap();
        std::fs::write(
            dir.path().join("profiles/lab.toml"),
            "description = \"ours\"\n[settings.lams]\nmax_rules = 20\n",
        )
        .unwrap();
        let p = Profile::load("lab", Some(dir.path())).unwrap();
        assert_eq!(p.description, "ours");
        assert_eq!(p.path, dir.path().join("profiles/lab.toml"));
        assert_eq!(
            Profile::names(Some(dir.path())),
            ["default", "paper", "lab"]
        );
        let e = Profile::load("nope", Some(dir.path()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown profile 'nope'") && e.contains("default, paper, lab"),
            "{e}"
        );
        std::fs::write(
            dir.path().join("profiles/lab.toml"),
            "description = \"ours\"\n[settings]\nprofile = \"paper\"\n",
        )
        .unwrap();
        let e = Profile::load("lab", Some(dir.path())).unwrap_err();
        assert!(
            e.to_string()
                .ends_with(": a profile cannot name another profile"),
            "{e}"
        );
        std::fs::write(dir.path().join("profiles/lab.toml"), "descripton = \"x\"\n").unwrap();
        let e = Profile::load("lab", Some(dir.path()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("profiles/lab.toml:1:1:"), "{e}");
    }
}
