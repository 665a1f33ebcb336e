//! lams' settings: one TOML file in the XDG config dir (or `--config PATH`), every field with a
//! default, unknown keys rejected with the file and line named.

use super::profile::{DEFAULT_PROFILE, Profile, ProfileError};
use crate::arm::kortex::KortexConfig;
use crate::arm::ros::RosConfig;
use crate::arm::ros::config::GripperFeedbackKind;
use crate::arm::safety::SafetyConfig;
use crate::arm::sim::SimConfig;
use crate::core::action::PitchConvention;
use crate::core::scene::GripperConfig;
use crate::core::{FullSpeeds, Speeds, StickResponse};
use crate::llm::{LlmConfig, NoLlm};
use crate::session::methods::lams::LamsConfig;
use crate::session::record::LogSettings;
use crate::session::settings::{InputMode, Scanning};
use crate::session::{Control, Method, Settings};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Which arm lams drives: the config's `arm` and `--arm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ArmKind {
    /// The simulated Gen3.
    #[default]
    Sim,
    /// A real Kinova Gen3 over the Kortex protocol.
    Kortex,
    /// Any ROS arm through rosbridge (the config's [ros] section, --ros-preset).
    Ros,
}

impl ArmKind {
    /// Whether this is a real arm: it stays where the last trial left it, so a study brings
    /// it back to the next trial's start (the simulated one starts every trial there).
    pub fn is_real(self) -> bool {
        match self {
            ArmKind::Sim => false,
            ArmKind::Kortex | ArmKind::Ros => true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The profile these settings stand on (`default`, `paper`, or a file in
    /// `<config dir>/profiles/`): its settings come first, this file's over them.
    pub profile: String,
    /// The prompt templates: `default` (lams' own, `prompts/`), `paper`, or a folder
    /// `<config dir>/profiles/<name>/`.
    pub prompt_set: String,
    /// Which rotation "Pitch up" names: `tip-up` (lams: the gripper's tip turns towards its
    /// top) or `theta-x` (the published study: Kortex angular x positive). The twist, the
    /// grounding's phrase and the prompt's description all follow it.
    pub pitch_up: PitchConvention,
    /// Theme name: a built-in (default-dark, light, high-contrast) or a file in
    /// `<config dir>/themes/`.
    pub theme: String,
    /// Task name or path to a task file.
    pub task: String,
    pub layout: usize,
    /// Switching method, by its name (`manual`, `grouped`, `lams`, … : `Method`); an unknown
    /// name is refused with the methods listed.
    pub method: Method,
    pub stick: StickResponse,
    /// The speeds at full deflection; with `pitch_up` they make the session's `Speeds`
    /// (`Config::speeds`).
    pub speeds: FullSpeeds,
    pub control: Control,
    pub keyboard: Keyboard,
    pub sim: SimConfig,
    pub llm: LlmSettings,
    pub lams: LamsConfig,
    /// The arm backend: `sim`, `kortex` or `ros`.
    pub arm: ArmKind,
    pub kortex: KortexConfig,
    pub ros: RosConfig,
    pub safety: SafetyConfig,
    pub input: InputConfig,
    pub scanning: Scanning,
    /// How grasps are decided: the gripper's feedback or geometry (docs/arms.md).
    pub gripper: GripperConfig,
}

/// `[input]`: how the person drives, and which mapping the input devices get.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputConfig {
    /// `stick`, `scanning` or `one-axis` (`--input scanning` and `--input one-axis` set it).
    pub mode: InputMode,
    /// The input mapping (`--input NAME`): a built-in one or `<config dir>/inputs/NAME.toml`;
    /// without one, each device gets the mapping that matches it.
    pub mapping: Option<String>,
    /// The one device to open with it (`--input-device`): a path (`/dev/input/event5`), a
    /// `vendor:product` or part of its name.
    pub device: Option<String>,
}

impl Config {
    /// What the screen should tell of settings that are valid each alone but meet badly: with
    /// one switch on a terminal that reports no key releases, a tap of the switch key shorter
    /// than `[keyboard] first_hold_ms` reads as a hold (the key counts as held that long
    /// waiting for its repeat), so `[scanning] long_press_ms` must be above it.
    pub fn input_notices(&self) -> Vec<String> {
        let mut notices = Vec::new();
        if self.input.mode == InputMode::Scanning
            && self.scanning.switches == 1
            && self.scanning.long_press_ms <= self.keyboard.first_hold_ms
        {
            notices.push(format!(
                "One switch: on a terminal without key releases a tap of the switch key reads \
                 as a hold ([scanning] long_press_ms = {} is not above [keyboard] \
                 first_hold_ms = {}); a device's switch is not affected",
                self.scanning.long_press_ms, self.keyboard.first_hold_ms
            ));
        }
        notices
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            profile: DEFAULT_PROFILE.into(),
            prompt_set: crate::core::prompt::DEFAULT_SET.into(),
            pitch_up: PitchConvention::default(),
            theme: "default-dark".into(),
            task: "water-pouring".into(),
            layout: 0,
            method: Method::Manual,
            stick: StickResponse::default(),
            speeds: FullSpeeds::default(),
            control: Control::default(),
            keyboard: Keyboard::default(),
            sim: SimConfig::default(),
            llm: LlmSettings::default(),
            lams: LamsConfig::default(),
            arm: ArmKind::Sim,
            kortex: KortexConfig::default(),
            ros: RosConfig::default(),
            safety: SafetyConfig::default(),
            input: InputConfig::default(),
            scanning: Scanning::default(),
            gripper: GripperConfig::default(),
        }
    }
}

/// What the session takes from the config: its `[control]`, `[stick]` and `[speeds]`.
impl From<&Config> for Settings {
    fn from(config: &Config) -> Settings {
        Settings {
            control: config.control,
            stick: config.stick,
            speeds: config.speeds(),
            input: config.input.mode,
            scanning: config.scanning,
            gripper: config.gripper.resolved(config.feels_gripper()),
        }
    }
}

/// How key presses become a held stick on terminals that report no key releases.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Keyboard {
    /// After the first press, the direction stays pushed this long waiting for the terminal's
    /// key repeat to start (typical repeat delays are 250–600 ms).
    pub first_hold_ms: u64,
    /// After each repeat, the direction stays pushed this long waiting for the next one.
    pub repeat_hold_ms: u64,
    /// Stick deflection a key gives (0 to 1).
    pub deflection: f64,
}

impl Keyboard {
    pub fn validate(&self) -> Result<(), DeflectionError> {
        if self.deflection > 0.0 && self.deflection <= 1.0 {
            Ok(())
        } else {
            Err(DeflectionError(self.deflection))
        }
    }
}

/// A key's deflection that is not a stick's (named as under `[keyboard]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("deflection = {0} must be above 0 and at most 1")]
pub struct DeflectionError(pub f64);

impl Default for Keyboard {
    fn default() -> Self {
        Keyboard {
            first_hold_ms: 550,
            repeat_hold_ms: 120,
            deflection: 1.0,
        }
    }
}

/// The LLM server. Empty strings defer to the environment (`OPENAI_BASE_URL`, `LAMS_MODEL`,
/// `OPENAI_API_KEY`, `LAMS_API_KEY_FILE`); command-line flags beat both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LlmSettings {
    pub base_url: String,
    pub model: String,
    /// A file holding the API key (the key itself never goes in this file).
    pub key_file: String,
    /// Constrain answers with a JSON schema (`response_format`).
    pub json_schema: bool,
    /// With `--llm local`: predictions and rule writes in llama-server slots of their own
    /// (`id_slot` 0 and 1; the server needs `--parallel 2`, as `scripts/local-llm.sh` starts
    /// it). Ignored for other servers.
    pub llama_slots: bool,
    /// With `--llm local`: when the rules change, and when the arm comes to rest, send the
    /// prompt as far as it is known (the new rules; the state it stops in) to the predictions'
    /// slot at once, a one-token request, so the pause's prediction finds it processed.
    /// Ignored for other servers.
    pub warm_cache: bool,
    /// With the JSON schema: each group's value as `"full"` (`"C: Pitch up"`, as published) or
    /// `"letters"` (`"C"`: 11 answer tokens fewer, so a local model answers sooner).
    pub answer_form: crate::llm::schema::AnswerForm,
    /// Alternatives per token (at most 20).
    pub top_logprobs: u8,
    pub connect_timeout_ms: u64,
    pub request_timeout_ms: u64,
    pub max_retries: u32,
}

impl Default for LlmSettings {
    fn default() -> Self {
        let d = LlmConfig::default();
        LlmSettings {
            base_url: String::new(),
            model: String::new(),
            key_file: String::new(),
            json_schema: d.json_schema,
            llama_slots: true,
            warm_cache: true,
            answer_form: crate::llm::schema::AnswerForm::Letters,
            top_logprobs: d.top_logprobs,
            connect_timeout_ms: d.connect_timeout.as_millis() as u64,
            request_timeout_ms: d.request_timeout.as_millis() as u64,
            max_retries: d.max_retries,
        }
    }
}

/// LLM timeouts that would never wait, or retries without end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("timeouts must be above 0 ms and max_retries at most 10")]
pub struct LlmLimitsError;

impl LlmSettings {
    pub fn validate(&self) -> Result<(), LlmLimitsError> {
        if self.connect_timeout_ms == 0 || self.request_timeout_ms == 0 || self.max_retries > 10 {
            Err(LlmLimitsError)
        } else {
            Ok(())
        }
    }

    /// The client's configuration: `flags` (base URL, model) over the environment over this
    /// file. An error says why lams runs without an LLM.
    pub fn resolve(
        &self,
        url_flag: Option<&str>,
        model_flag: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<LlmConfig, NoLlm> {
        use crate::llm::config::{ENV_API_KEY_FILE, ENV_BASE_URL, ENV_MODEL};
        let file = |v: &str| Some(v.to_string()).filter(|v| !v.trim().is_empty());
        let lookup = |name: &str| -> Option<String> {
            let (flag, from_file) = match name {
                n if n == ENV_BASE_URL => (url_flag.map(str::to_string), file(&self.base_url)),
                n if n == ENV_MODEL => (model_flag.map(str::to_string), file(&self.model)),
                n if n == ENV_API_KEY_FILE => (None, file(&self.key_file)),
                _ => (None, None),
            };
            flag.or_else(|| env(name).filter(|v| !v.trim().is_empty()))
                .or(from_file)
        };
        let cfg = LlmConfig::from_lookup(lookup).map_err(NoLlm::settings)?;
        Ok(self.tune(cfg))
    }

    /// The client's configuration for the local server that `scripts/local-llm.sh` runs
    /// (`--llm local`): loopback, port `$LAMS_LOCAL_LLM_PORT` (default 8080), no API key
    /// even when one is set for a cloud server, and the model `model_flag` or "local" (a
    /// llama.cpp server answers with the one model it has loaded). Answers are always
    /// constrained by the JSON schema: a small local model answers in prose without it.
    pub fn resolve_local(
        &self,
        model_flag: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<LlmConfig, NoLlm> {
        let port = match env(ENV_LOCAL_LLM_PORT).filter(|v| !v.trim().is_empty()) {
            None => DEFAULT_LOCAL_LLM_PORT,
            Some(v) => v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| NoLlm::LocalPort {
                    variable: ENV_LOCAL_LLM_PORT,
                    value: v.clone(),
                })?,
        };
        let cfg = LlmConfig {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            model: model_flag
                .filter(|m| !m.trim().is_empty())
                .unwrap_or(LOCAL_MODEL)
                .to_string(),
            api_key: None,
            ..Default::default()
        };
        let mut cfg = self.tune(cfg);
        cfg.json_schema = true;
        cfg.llama_slots = self.llama_slots;
        cfg.warm_cache = self.warm_cache;
        Ok(cfg)
    }

    /// This file's tuning on top of where the server is.
    fn tune(&self, mut cfg: LlmConfig) -> LlmConfig {
        cfg.json_schema = self.json_schema;
        cfg.answer_form = self.answer_form;
        cfg.top_logprobs = self.top_logprobs.min(crate::llm::config::MAX_TOP_LOGPROBS);
        cfg.connect_timeout = Duration::from_millis(self.connect_timeout_ms);
        cfg.request_timeout = Duration::from_millis(self.request_timeout_ms);
        cfg.max_retries = self.max_retries;
        cfg
    }
}

/// The variable naming the local server's port, read by lams and `scripts/local-llm.sh`.
pub const ENV_LOCAL_LLM_PORT: &str = "LAMS_LOCAL_LLM_PORT";
/// The local server's port when `$LAMS_LOCAL_LLM_PORT` is not set.
pub const DEFAULT_LOCAL_LLM_PORT: u16 = 8080;
/// The model name sent to the local server.
pub const LOCAL_MODEL: &str = "local";

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Parse(#[from] super::TomlError),
    #[error("{path}: {reason}")]
    Invalid {
        path: PathBuf,
        reason: InvalidConfig,
    },
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// The profile a config file names (`profile = …`) cannot be used: the file's line says
    /// where it is named.
    #[error("{}:{line}:{column}: {source}", path.display())]
    NamedProfile {
        path: PathBuf,
        line: usize,
        column: usize,
        source: ProfileError,
    },
}

impl ConfigError {
    /// `source`, met loading the profile the config in `text` (the file at `path`) names.
    fn named_profile(text: &str, path: &Path, source: ProfileError) -> ConfigError {
        #[derive(Deserialize)]
        struct Named {
            profile: Option<toml::Spanned<String>>,
        }
        let at = toml::from_str::<Named>(text)
            .ok()
            .and_then(|n| n.profile)
            .map_or(0, |p| p.span().start);
        let at = crate::core::LineCol::of(text, at);
        ConfigError::NamedProfile {
            path: path.into(),
            line: at.line,
            column: at.column,
            source,
        }
    }

    /// A TOML error in `text` (the file at `path`), named by its line and column.
    pub fn parse(text: &str, path: &Path, e: toml::de::Error) -> ConfigError {
        ConfigError::Parse(super::TomlError::new(text, path, &e))
    }
}

/// The XDG directories lams uses.
pub fn project_dirs() -> Option<directories::ProjectDirs> {
    directories::ProjectDirs::from("", "", "lams")
}

pub fn config_dir() -> Option<PathBuf> {
    project_dirs().map(|d| d.config_dir().to_path_buf())
}

/// Where learned rules are kept: the XDG data dir (`~/.local/share/lams`).
pub fn data_dir() -> Option<PathBuf> {
    project_dirs().map(|d| d.data_dir().to_path_buf())
}

/// Where the log file goes: the XDG state dir (`~/.local/state/lams`), else the data dir.
pub fn state_dir() -> Option<PathBuf> {
    project_dirs().map(|d| d.state_dir().unwrap_or(d.data_local_dir()).to_path_buf())
}

impl Config {
    /// The config in `text` (the file at `path`), over the profile it names among the
    /// built-ins.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        Config::parse_in(text, path, None, None)
    }

    /// The config in `text` over its profile: `profile` if given (the command line), else
    /// the one the file names, else `default`; user profiles are looked up in `config_dir`.
    pub fn parse_in(
        text: &str,
        path: &Path,
        profile: Option<&str>,
        config_dir: Option<&Path>,
    ) -> Result<Config, ConfigError> {
        let parse_error = |e| ConfigError::parse(text, path, e);
        // Read on its own first, so a wrong key or value is named with this file's line.
        let alone: Config = toml::from_str(text).map_err(parse_error)?;
        let table: toml::Table = toml::from_str(text).map_err(parse_error)?;
        // A profile named on the command line is the command line's mistake; one named in the
        // file is the file's, at the line of its `profile = …`.
        let profile = match profile {
            Some(p) => Profile::load(p, config_dir)?,
            None => Profile::load(&alone.profile, config_dir)
                .map_err(|source| ConfigError::named_profile(text, path, source))?,
        };
        Config::of_profile(&profile)?;
        Config::from_table(layered(&profile, table)).map_err(|reason| ConfigError::Invalid {
            path: path.into(),
            reason,
        })
    }

    /// lams' defaults with `profile`'s settings, checked as a config: a wrong key or value is
    /// named with its line in the profile's file, and the settings must make a valid config on
    /// their own.
    pub fn of_profile(profile: &Profile) -> Result<Config, ConfigError> {
        #[derive(Deserialize)]
        struct Typed {
            #[serde(default)]
            #[allow(dead_code)]
            settings: Config,
        }
        toml::from_str::<Typed>(&profile.text)
            .map_err(|e| ConfigError::parse(&profile.text, &profile.path, e))?;
        Config::from_table(layered(profile, toml::Table::new())).map_err(|reason| {
            ConfigError::Invalid {
                path: profile.path.clone(),
                reason,
            }
        })
    }

    /// A config from a config file's keys (profile applied already), checked.
    pub fn from_table(table: toml::Table) -> Result<Config, InvalidConfig> {
        let config: Config = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| InvalidConfig::Value(e.message().to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// How an action becomes a velocity: `[speeds]`, with `pitch_up` naming the rotation
    /// "Pitch up" commands.
    pub fn speeds(&self) -> Speeds {
        Speeds {
            full: self.speeds,
            pitch: self.pitch_up,
        }
    }

    /// Loads `explicit` (which must exist), else `<config dir>/config.toml` if present, else
    /// the defaults. Returns the config and the file it came from.
    pub fn load(explicit: Option<&Path>) -> Result<(Config, Option<PathBuf>), ConfigError> {
        Config::load_in(explicit, None, config_dir().as_deref())
    }

    /// As [`Config::load`], over the profile `profile` names (else the file's, else
    /// `default`), with user profiles in `config_dir`.
    pub fn load_in(
        explicit: Option<&Path>,
        profile: Option<&str>,
        config_dir: Option<&Path>,
    ) -> Result<(Config, Option<PathBuf>), ConfigError> {
        let path = match explicit {
            Some(p) => p.to_path_buf(),
            None => match config_dir.map(|d| d.join("config.toml")) {
                Some(p) if p.exists() => p,
                _ => {
                    let name = profile.unwrap_or(DEFAULT_PROFILE);
                    let config = Config::of_profile(&Profile::load(name, config_dir)?)?;
                    return Ok((config, None));
                }
            },
        };
        let text = std::fs::read_to_string(&path).map_err(|source| ConfigError::Read {
            path: path.clone(),
            source,
        })?;
        Ok((
            Config::parse_in(&text, &path, profile, config_dir)?,
            Some(path),
        ))
    }

    /// Each section checks itself; what spans sections (the arm and its interface) is
    /// checked here.
    fn validate(&self) -> Result<(), InvalidConfig> {
        self.speeds.validate()?;
        self.stick.validate()?;
        self.control.validate()?;
        self.keyboard.validate()?;
        self.sim.validate()?;
        self.llm.validate()?;
        self.lams.validate()?;
        // Checked whatever the arm, so that a mistake shows before `--arm ros` meets it.
        let iface = self.ros.validate()?;
        if self.arm == ArmKind::Ros {
            iface.check_watchdog(self.safety.watchdog_ms)?;
        }
        self.safety.validate()?;
        self.scanning.validate()?;
        self.gripper.validate()?;
        Ok(())
    }

    /// Whether the arm reports its gripper's position, so that `[gripper] grasp = "auto"`
    /// feels grasps: a Kortex arm does, a ROS arm when its interface reads a gripper feedback,
    /// the simulated arm has no physics to feel with.
    pub fn feels_gripper(&self) -> bool {
        match self.arm {
            ArmKind::Sim => false,
            ArmKind::Kortex => true,
            ArmKind::Ros => self
                .ros
                .interface()
                .is_ok_and(|i| i.gripper.feedback != GripperFeedbackKind::None),
        }
    }
}

/// `file` (a config file's keys) over `profile`'s settings, naming the profile.
fn layered(profile: &Profile, file: toml::Table) -> toml::Table {
    let mut merged = profile.settings.clone();
    merge(&mut merged, file);
    merged.insert("profile".into(), toml::Value::String(profile.name.clone()));
    merged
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

/// One setting a profile or a config changes from lams' defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The dotted key, as a config file writes it (`lams.grounding.format`).
    pub key: String,
    pub default: serde_json::Value,
    pub value: serde_json::Value,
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

/// Why a config (a file over its profile, or a profile alone) cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidConfig {
    /// A key's value is of the wrong kind (the TOML reader's words).
    #[error("{0}")]
    Value(String),
    #[error("speeds.{0}")]
    Speeds(#[from] crate::core::twist::SpeedsError),
    #[error("stick.{0}")]
    Stick(#[from] crate::core::twist::DeadzoneError),
    #[error("control.{0}")]
    Control(#[from] crate::session::settings::ControlError),
    #[error("keyboard.{0}")]
    Keyboard(#[from] DeflectionError),
    #[error("sim.{0}")]
    Sim(#[from] crate::arm::sim::SimConfigError),
    #[error("llm: {0}")]
    Llm(#[from] LlmLimitsError),
    #[error("lams.{0}")]
    Lams(#[from] crate::session::methods::lams::LamsConfigError),
    #[error("{0}")]
    Ros(#[from] crate::arm::ros::RosError),
    #[error("safety: {0}")]
    Safety(#[from] crate::arm::safety::SafetyLimitError),
    #[error("scanning.{0}")]
    Scanning(#[from] crate::session::settings::ScanningError),
    #[error("gripper.{0}")]
    Gripper(#[from] crate::core::scene::GripperError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::grounding::{AngleRange, ReleasedObjects, StateFormat};
    use crate::session::methods::lams::RuleUpdate;

    /// Found by fuzzing (fuzz/regressions/edited_files/profile-unknown-named-by-the-file): a
    /// config naming a profile that does not exist said which profiles there are, but not
    /// which file named it.
    #[test]
    fn an_unknown_profile_named_by_the_file_is_the_files_mistake_at_its_line() {
        let text = "arm = \"sim\"\nprofile = \"p=aper\"\n\n[speeds]\n";
        let e = Config::parse(text, Path::new("/home/u/.config/lams/config.toml"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/home/u/.config/lams/config.toml:2:11: unknown profile 'p=aper'; profiles: \
             default, paper"
        );
        // Named on the command line, it is not the file's.
        let e = Config::parse_in("", Path::new("config.toml"), Some("papr"), None)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "unknown profile 'papr'; profiles: default, paper");
    }

    #[test]
    fn the_paper_profile_sets_every_published_row_and_default_sets_none() {
        let d = Profile::load("default", None).unwrap();
        assert!(Config::of_profile(&d).unwrap().differences().is_empty());
        let p = Profile::load("paper", None).unwrap();
        let c = Config::of_profile(&p).unwrap();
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
        for diff in c.differences() {
            if diff.key != "profile" {
                assert!(p.notes.contains_key(&diff.key), "no note for {}", diff.key);
            }
        }
        for key in p.notes.keys() {
            assert!(
                c.differences().iter().any(|d| &d.key == key),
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
        let lab = Profile::load("lab", Some(dir.path())).unwrap();
        let e = Config::of_profile(&lab).unwrap_err().to_string();
        assert!(e.contains("profiles/lab.toml:3:10:"), "{e}");
        assert!(e.contains("jsn"), "{e}");
        // A config standing on it is refused with the same words.
        let e = Config::parse_in("", &path, Some("lab"), Some(dir.path()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("profiles/lab.toml:3:10:"), "{e}");
        std::fs::write(
            dir.path().join("profiles/lab.toml"),
            "description = \"ours\"\n[settings]\nprofile = \"paper\"\n",
        )
        .unwrap();
        assert!(Config::load_in(Some(&path), Some("lab"), Some(dir.path())).is_err());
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

    #[test]
    fn empty_file_is_all_defaults() {
        assert_eq!(
            Config::parse("", Path::new("c.toml")).unwrap(),
            Config::default()
        );
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = Config::parse(
            "theme = \"light\"\n[speeds]\ntranslaton = 0.1\n",
            Path::new("c.toml"),
        )
        .unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("c.toml:3:1: "), "{msg}");
        assert!(msg.contains("translaton"), "{msg}");
        let e = Config::parse("[speeds]\ntranslation = 3.0\n", Path::new("c.toml")).unwrap_err();
        assert!(e.to_string().contains("speeds.translation = 3"), "{e}");
        let e = Config::parse("[control]\nwatchdog_ms = 5\n", Path::new("c.toml")).unwrap_err();
        assert!(e.to_string().contains("watchdog_ms"), "{e}");
    }

    #[test]
    fn the_arm_is_one_of_the_backends_and_an_unknown_one_is_named_with_the_choices() {
        for (text, arm, real) in [
            ("sim", ArmKind::Sim, false),
            ("kortex", ArmKind::Kortex, true),
            ("ros", ArmKind::Ros, true),
        ] {
            let c = Config::parse(&format!("arm = \"{text}\"\n"), Path::new("c.toml")).unwrap();
            assert_eq!((c.arm, c.arm.is_real()), (arm, real));
            assert!(
                toml::to_string(&c)
                    .unwrap()
                    .contains(&format!("arm = \"{text}\""))
            );
        }
        assert_eq!(Config::default().arm, ArmKind::Sim);
        let e = Config::parse("layout = 1\narm = \"ur5\"\n", Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:2:"), "{e}");
        assert!(
            e.contains("ur5") && e.contains("`sim`, `kortex`, `ros`"),
            "{e}"
        );
    }

    #[test]
    fn each_section_says_what_is_wrong_with_it_in_the_words_it_always_did() {
        for (text, message) in [
            (
                "[speeds]\nroll = 0\n",
                "speeds.roll = 0 is out of range: it must be above 0 and at most 90",
            ),
            (
                "[stick]\ndeadzone = 0.95\n",
                "stick.deadzone = 0.95 must be at least 0 and below 0.95",
            ),
            (
                "[control]\nwatchdog_ms = 5\n",
                "control.watchdog_ms = 5 must be at least two control periods (40 ms) and at most 1000",
            ),
            (
                "[control]\nearly_settle_ms = 9000\n",
                "control.early_settle_ms = 9000 must be at most control.pause_ms (1500)",
            ),
            (
                "[keyboard]\ndeflection = 2.0\n",
                "keyboard.deflection = 2 must be above 0 and at most 1",
            ),
            (
                "[sim.workspace]\nmin_cm = [0.0, 0.0, 0.0]\nmax_cm = [1.0, 0.0, 1.0]\n",
                "sim.workspace axis 1: min 0 must be below max 0",
            ),
            (
                "[llm]\nmax_retries = 11\n",
                "llm: timeouts must be above 0 ms and max_retries at most 10",
            ),
            (
                "[lams.selection]\nsecond_choice_threshold = 1.0\n",
                "lams.selection.second_choice_threshold = 1 must be at least 0 and below 1",
            ),
            (
                "[lams.grounding]\nclose_cm = 0.0\n",
                "lams.grounding.close_cm = 0 must be above 0",
            ),
            (
                "[lams]\nmax_rules = 0\n",
                "lams.max_rules = 0 must be between 1 and 100",
            ),
            (
                "[safety]\nmax_linear = 0.9\n",
                "safety: safety.max_linear is 0.9: it must be above 0 and at most 0.5",
            ),
            (
                "[safety.workspace]\nmin_cm = [2.0, 0.0, 0.0]\nmax_cm = [1.0, 1.0, 1.0]\n",
                "safety: safety.workspace: workspace axis 0: min 2 must be below max 1",
            ),
        ] {
            let e = Config::parse(text, Path::new("c.toml")).unwrap_err();
            assert_eq!(e.to_string(), format!("c.toml: {message}"), "{text}");
        }
    }

    #[test]
    fn the_method_is_one_of_the_methods_and_an_unknown_one_is_named_with_the_choices() {
        let c = Config::parse("method = \"static-llm\"\n", Path::new("c.toml")).unwrap();
        assert_eq!(c.method, Method::StaticLlm);
        let e = Config::parse("layout = 1\nmethod = \"teleport\"\n", Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:2:"), "{e}");
        assert!(
            e.contains("unknown method 'teleport'; methods: manual, grouped, lams, static-llm"),
            "{e}"
        );
    }

    #[test]
    fn the_pitch_convention_reaches_the_session_however_the_config_was_made() {
        let built = Config {
            pitch_up: PitchConvention::ThetaX,
            ..Config::default()
        };
        let parsed = Config::parse("pitch_up = \"theta-x\"\n", Path::new("c.toml")).unwrap();
        for c in [built, parsed] {
            assert_eq!(Settings::from(&c).speeds.pitch, PitchConvention::ThetaX);
            assert_eq!(c.speeds().full, c.speeds);
        }
        assert_eq!(
            Settings::from(&Config::default()).speeds.pitch,
            PitchConvention::TipUp
        );
    }

    #[test]
    fn one_switch_with_a_long_press_under_the_keyboards_first_hold_is_told() {
        let mut c = Config::default();
        assert!(c.input_notices().is_empty());
        c.input.mode = InputMode::Scanning;
        assert!(c.input_notices().is_empty(), "two switches: no long press");
        c.scanning.switches = 1;
        let told = c.input_notices();
        assert_eq!(told.len(), 1);
        assert!(told[0].contains("long_press_ms = 500"), "{}", told[0]);
        c.scanning.long_press_ms = c.keyboard.first_hold_ms + 100;
        assert!(c.input_notices().is_empty());
    }

    #[test]
    fn the_configuration_doc_shows_the_defaults() {
        let doc = include_str!("../../docs/configuration.md");
        let start = doc
            .find("```toml\n# config.toml")
            .expect("docs/configuration.md has the config block");
        let block = &doc[start + 8..];
        let block = &block[..block.find("```").unwrap()];
        assert_eq!(
            Config::parse(block, Path::new("docs/configuration.md")).unwrap(),
            Config::default()
        );
        // Every section of the config appears in it.
        for section in [
            "[stick]",
            "[speeds]",
            "[control]",
            "[keyboard]",
            "[sim]",
            "[sim.workspace]",
            "[llm]",
            "[lams]",
            "[lams.grounding]",
            "[lams.selection]",
            "[kortex]",
            "[ros]",
            "[safety]",
            "[safety.workspace]",
            "[input]",
            "[scanning]",
            "[gripper]",
        ] {
            assert!(
                block.contains(section),
                "docs/configuration.md's config block lacks {section}"
            );
        }
    }

    #[test]
    fn the_local_server_is_on_loopback_with_no_key_whatever_the_environment() {
        let settings = LlmSettings {
            request_timeout_ms: 7_000,
            ..LlmSettings::default()
        };
        let env = |n: &str| match n {
            "OPENAI_API_KEY" => Some("sk-cloud".to_string()),
            "OPENAI_BASE_URL" => Some("https://example.invalid/v1".to_string()),
            _ => None,
        };
        let cfg = settings.resolve_local(None, env).unwrap();
        assert_eq!(cfg.base_url, "http://127.0.0.1:8080/v1");
        assert_eq!(cfg.model, LOCAL_MODEL);
        assert!(cfg.api_key.is_none());
        assert!(cfg.json_schema, "a small local model needs the grammar");
        assert_eq!(
            cfg.request_timeout,
            Duration::from_secs(7),
            "the file's tuning applies"
        );

        let port =
            |v: &'static str| move |n: &str| (n == ENV_LOCAL_LLM_PORT).then(|| v.to_string());
        let cfg = settings
            .resolve_local(Some("smollm2"), port("8091"))
            .unwrap();
        assert_eq!(cfg.base_url, "http://127.0.0.1:8091/v1");
        assert_eq!(cfg.model, "smollm2");
        for bad in ["0", "http", "70000"] {
            let err = settings.resolve_local(None, port(bad)).unwrap_err();
            assert!(err.to_string().contains(ENV_LOCAL_LLM_PORT), "{err}");
        }
    }
}
