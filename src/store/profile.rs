//! Profiles: named sets of settings that stand under the user's config, such as `paper` (the
//! study system as published) beside `default` (lams' own). A profile is data: a settings
//! table in `profiles/<name>.toml` (built in, or in `<config dir>/profiles/`), usually with a
//! prompt set of the same name in `profiles/<name>/`.
//!
//! Settings stack: lams' defaults, then the profile's `[settings]`, then the config file, then
//! the command line. A config file may therefore switch one row of a profile back.

use super::assets::{Assets, Origin};
use super::config::{Config, ConfigError, InvalidConfig};
use crate::session::record::LogSettings;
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

/// A loaded, checked profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub name: String,
    pub description: String,
    /// A config file's keys: what the profile sets.
    pub settings: toml::Table,
    pub notes: BTreeMap<String, String>,
    pub origin: Origin,
}

/// One setting a profile or a config changes from lams' defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The dotted key, as a config file writes it (`lams.grounding.format`).
    pub key: String,
    pub default: serde_json::Value,
    pub value: serde_json::Value,
}

impl Profile {
    /// The profile `name`: the user's `<config dir>/profiles/<name>.toml`, else the built-in.
    pub fn load(name: &str, config_dir: Option<&Path>) -> Result<Profile, ConfigError> {
        let asset = PROFILES
            .find(name, config_dir)
            .map_err(|e| ConfigError::Read {
                path: e.path,
                source: e.source,
            })?
            .ok_or_else(|| ConfigError::UnknownProfile {
                name: name.to_string(),
                known: Profile::names(config_dir).join(", "),
            })?;
        let path = match &asset.origin {
            Origin::File(p) => p.clone(),
            Origin::Builtin => PathBuf::from(format!("profiles/{name}.toml")),
        };
        let file: ProfileFile =
            toml::from_str(&asset.text).map_err(|e| ConfigError::parse(&asset.text, &path, e))?;
        // The settings read as a config, so a wrong key or value is named with its line.
        #[derive(Deserialize)]
        struct Typed {
            #[serde(default)]
            #[allow(dead_code)]
            settings: Config,
        }
        toml::from_str::<Typed>(&asset.text)
            .map_err(|e| ConfigError::parse(&asset.text, &path, e))?;
        if file.settings.contains_key("profile") {
            return Err(ConfigError::Invalid {
                path,
                reason: InvalidConfig::ProfileInProfile,
            });
        }
        let profile = Profile {
            name: name.to_string(),
            description: file.description,
            settings: file.settings,
            notes: file.notes,
            origin: asset.origin,
        };
        // Its settings must make a valid config on their own.
        profile.config().map_err(|reason| ConfigError::Invalid {
            path: path.clone(),
            reason,
        })?;
        Ok(profile)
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

    /// lams' defaults with this profile's settings.
    pub fn config(&self) -> Result<Config, InvalidConfig> {
        Config::from_table(self.with(toml::Table::new()))
    }

    /// `file` (a config file's keys) over this profile's settings, naming this profile.
    pub fn with(&self, file: toml::Table) -> toml::Table {
        let mut merged = self.settings.clone();
        merge(&mut merged, file);
        merged.insert("profile".into(), toml::Value::String(self.name.clone()));
        merged
    }

    /// What this profile changes from lams' defaults, key by key.
    pub fn differences(&self) -> Vec<Difference> {
        self.config().map(|c| c.differences()).unwrap_or_default()
    }

    /// The file it came from, for messages.
    pub fn source(&self) -> String {
        match &self.origin {
            Origin::File(p) => p.display().to_string(),
            Origin::Builtin => "built in".into(),
        }
    }
}

/// Puts `over`'s keys into `base`; tables merge key by key, anything else replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// The leaves of `value` by dotted key.
fn flatten(prefix: &str, value: &serde_json::Value, out: &mut BTreeMap<String, serde_json::Value>) {
    match value {
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        v => {
            out.insert(prefix.to_string(), v.clone());
        }
    }
}

impl Config {
    /// The settings that differ from lams' defaults, by dotted key, sorted; secrets (any key
    /// naming a password) are never among them.
    pub fn differences(&self) -> Vec<Difference> {
        let leaves = |c: &Config| {
            let mut out = BTreeMap::new();
            flatten("", &serde_json::to_value(c).unwrap_or_default(), &mut out);
            out
        };
        let defaults = leaves(&Config::default());
        leaves(self)
            .into_iter()
            .filter(|(key, _)| !key.contains("password"))
            .filter_map(|(key, value)| {
                let default = defaults
                    .get(&key)
                    .cloned()
                    .unwrap_or(serde_json::Value::Null);
                (default != value).then_some(Difference {
                    key,
                    default,
                    value,
                })
            })
            .collect()
    }
}

impl Config {
    /// What a session log records of these settings: the profile and every setting that
    /// differs from lams' defaults.
    pub fn log_settings(&self) -> LogSettings {
        LogSettings {
            profile: self.profile.clone(),
            settings: self
                .differences()
                .into_iter()
                .map(|d| (d.key, d.value))
                .collect(),
        }
    }
}

/// `lams profile show`: what the profile is, each setting it changes with lams' default and
/// why, and the prompt templates its prompt set replaces.
pub fn show(profile: &Profile, templates: &[String]) -> String {
    let mut s = format!(
        "profile {}: {}\nfrom: {}\n",
        profile.name,
        profile.description,
        profile.source()
    );
    let diffs = profile.differences();
    if diffs.is_empty() {
        s.push_str("\nsettings: all at lams' defaults\n");
    } else {
        s.push_str("\nsettings (lams' default -> this profile):\n");
        let width = diffs.iter().map(|d| d.key.len()).max().unwrap_or(0);
        for d in &diffs {
            s.push_str(&format!(
                "  {:<width$}  {} -> {}\n",
                d.key,
                d.default,
                d.value,
                width = width
            ));
            if let Some(note) = profile.notes.get(&d.key) {
                s.push_str(&format!("  {:<width$}    {note}\n", "", width = width));
            }
        }
    }
    if !templates.is_empty() {
        s.push_str(&format!(
            "\nprompt templates replaced: {}\n",
            templates.join(", ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::PitchConvention;
    use crate::core::grounding::{AngleRange, ReleasedObjects, StateFormat};
    use crate::session::methods::lams::RuleUpdate;

    #[test]
    fn the_paper_profile_sets_every_published_row_and_default_sets_none() {
        let d = Profile::load("default", None).unwrap();
        assert!(d.differences().is_empty());
        let p = Profile::load("paper", None).unwrap();
        let c = p.config().unwrap();
        assert_eq!(c.profile, "paper");
        assert_eq!(c.prompt_set, "paper");
        assert_eq!(c.pitch_up, PitchConvention::ThetaX);
        assert_eq!(c.speeds().pitch, PitchConvention::ThetaX);
        assert_eq!(c.lams.rule_update, RuleUpdate::Append);
        assert_eq!(c.lams.grounding.format, StateFormat::Json);
        assert_eq!(c.lams.grounding.released, ReleasedObjects::Dropped);
        assert_eq!(c.lams.grounding.angles, AngleRange::Full);
        // Where the paper and the published code disagree, the paper's value stands.
        assert_eq!(c.lams.grounding.angle_step_deg, 15.0);
        assert_eq!(c.lams.grounding.close_deg, 15.0);
        assert_eq!(c.lams.selection.second_choice_threshold, 0.2);
        // Every setting it changes has its reason.
        for diff in p.differences() {
            if diff.key != "profile" {
                assert!(p.notes.contains_key(&diff.key), "no note for {}", diff.key);
            }
        }
        for key in p.notes.keys() {
            assert!(
                p.differences().iter().any(|d| &d.key == key),
                "a note for {key}, which the profile does not change"
            );
        }
    }

    #[test]
    fn a_config_file_stands_over_its_profile_and_a_user_profile_is_checked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        std::fs::write(
            &path,
            "profile = \"paper\"\n[lams]\nrule_update = \"revise\"\n",
        )
        .unwrap();
        let (c, _) = Config::load_in(Some(&path), None, Some(dir.path())).unwrap();
        assert_eq!(c.profile, "paper");
        assert_eq!(c.lams.rule_update, RuleUpdate::Revise, "the file wins");
        assert_eq!(c.lams.grounding.format, StateFormat::Json, "the rest stays");
        // The flag beats the file's profile.
        let (c, _) = Config::load_in(Some(&path), Some("default"), Some(dir.path())).unwrap();
        assert_eq!(c.profile, "default");
        assert_eq!(c.lams.grounding.format, StateFormat::Lines);

        std::fs::create_dir_all(dir.path().join("profiles")).unwrap();
        std::fs::write(
            dir.path().join("profiles/lab.toml"),
            "description = \"ours\"\n[settings.lams.grounding]\nformat = \"jsn\"\n",
        )
        .unwrap();
        let e = Profile::load("lab", Some(dir.path()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("profiles/lab.toml:3:10:"), "{e}");
        assert!(e.contains("jsn"), "{e}");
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
        assert!(Profile::load("lab", Some(dir.path())).is_err());
    }

    #[test]
    fn show_lists_each_change_with_its_default_and_why() {
        let p = Profile::load("paper", None).unwrap();
        let text = show(&p, &["predict".into()]);
        assert!(
            text.contains("lams.grounding.format") && text.contains("\"lines\" -> \"json\""),
            "{text}"
        );
        assert!(text.contains("pitch_up"), "{text}");
        assert!(text.contains("Kortex angular x"), "{text}");
        assert!(
            text.contains("prompt templates replaced: predict"),
            "{text}"
        );
    }

    #[test]
    fn differences_never_carry_a_password() {
        let mut c = Config::default();
        c.kortex.password = crate::arm::kortex::Password::new("hunter2");
        c.lams.max_rules = 20;
        let d = c.differences();
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(d[0].key, "lams.max_rules");
        assert!(!format!("{d:?}").contains("hunter2"));
    }
}
