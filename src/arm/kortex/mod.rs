//! A Kinova Gen3 driven natively over the Kortex protocol (TCP port 10000): `KortexArm`
//! implements `ArmBackend` without blocking. A background thread runs a tokio client task
//! that logs in, sets single-level servoing, forwards commands, polls the pose and gripper,
//! and reconnects with backoff; the caller only queues commands and reads the latest state.
//!
//! Kortex executes the last twist until told otherwise, so the client never replays a twist
//! across a reconnect, sends Stop after every (re)connect, and stops the arm itself when the
//! caller goes quiet; the session's short inactivity timeout is the arm's own backstop when
//! this whole process freezes.

mod client;
pub mod frame;
pub mod messages;

pub use client::{Answer, LinkError, Refusal, read_answer};

use crate::arm::{ArmBackend, ArmCommand, ArmError, ArmState};
use crate::core::Time;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::time::Duration;

/// The environment variables that override the configured credentials.
pub const ENV_USER: &str = "LAMS_ARM_USER";
pub const ENV_PASSWORD: &str = "LAMS_ARM_PASSWORD";

/// A password that never shows: `Debug`, `Display` and `Serialize` all redact it.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct Password(String);

impl Password {
    pub const REDACTED: &'static str = "<redacted>";

    pub fn new(secret: impl Into<String>) -> Password {
        Password(secret.into())
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The secret itself, for the login message only.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Password {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(Password::REDACTED)
    }
}

impl std::fmt::Display for Password {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(Password::REDACTED)
    }
}

/// An empty password serialises as empty (so a default config round-trips); any other as the
/// redaction marker, so a written-out config never holds the secret.
impl Serialize for Password {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_empty() {
            s.serialize_str("")
        } else {
            s.serialize_str(Password::REDACTED)
        }
    }
}

impl<'de> Deserialize<'de> for Password {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d).map(Password)
    }
}

/// How to reach and log in to the arm. Every field has a default; credentials may also come
/// from `LAMS_ARM_USER` / `LAMS_ARM_PASSWORD` (see [`KortexConfig::apply_env`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KortexConfig {
    /// The arm's address (Kinova's factory default is 192.168.1.10).
    pub ip: String,
    pub port: u16,
    pub username: String,
    pub password: Password,
    /// The connection inactivity timeout given to the arm at login: when it hears nothing
    /// from lams for this long it stops any motion lams started (the backstop for a frozen
    /// robot PC). 500 to 2000 ms; the published study used 2000. (Read also under its old
    /// name, `inactivity_timeout_ms`.)
    #[serde(alias = "inactivity_timeout_ms")]
    pub connection_timeout_ms: u64,
    /// The session inactivity timeout given to the arm at login: after this long without a
    /// word from lams the arm closes the session. Long, as in Kinova's examples and the
    /// published study (10 s): it has no safety role (the connection timeout has), and a short
    /// one only logs lams out after a hiccup. At least the connection timeout, at most 10 min.
    pub session_timeout_ms: u64,
    /// How long a TCP connect may take.
    pub connect_timeout_ms: u64,
    /// A twist, poll, Stop or e-stop unanswered for this long means the link is lost. Short:
    /// the twist path must notice a dead arm quickly.
    pub rpc_timeout_ms: u64,
    /// The same for the calls an arm may be slow to answer under load: CreateSession and
    /// everything else at login, SetServoingMode, ClearFaults, CloseSession. Kinova's own
    /// client waits 10 s for any answer.
    pub slow_rpc_timeout_ms: u64,
    /// Pose and gripper polls per second (at least 40).
    pub poll_hz: f64,
    /// The client stops the arm itself when the caller sent no motion command for this long
    /// while the arm moves: the backstop for a hung control loop in a live process.
    pub command_timeout_ms: u64,
    /// Reconnect backoff: the first wait, doubling up to the maximum.
    pub reconnect_min_ms: u64,
    pub reconnect_max_ms: u64,
    /// The finger id gripper commands address (Kinova's examples use 1).
    pub gripper_finger: u32,
}

impl Default for KortexConfig {
    fn default() -> Self {
        KortexConfig {
            ip: "192.168.1.10".into(),
            port: 10000,
            username: "admin".into(),
            password: Password::default(),
            connection_timeout_ms: 1000,
            session_timeout_ms: 10_000,
            connect_timeout_ms: 2000,
            rpc_timeout_ms: 1000,
            slow_rpc_timeout_ms: 10_000,
            poll_hz: 50.0,
            command_timeout_ms: 250,
            reconnect_min_ms: 100,
            reconnect_max_ms: 2000,
            gripper_finger: 1,
        }
    }
}

impl KortexConfig {
    /// Takes the user name and password from `LAMS_ARM_USER` / `LAMS_ARM_PASSWORD` when set
    /// and not empty; they win over the config file.
    pub fn apply_env(&mut self) {
        self.apply_env_with(|k| std::env::var(k).ok());
    }

    /// [`apply_env`](Self::apply_env) with the environment passed in (for tests).
    pub fn apply_env_with(&mut self, lookup: impl Fn(&str) -> Option<String>) {
        if let Some(u) = lookup(ENV_USER).filter(|u| !u.is_empty()) {
            self.username = u;
        }
        if let Some(p) = lookup(ENV_PASSWORD).filter(|p| !p.is_empty()) {
            self.password = Password(p);
        }
    }

    pub fn validate(&self) -> Result<(), KortexError> {
        let bad = |m: String| Err(KortexError::Config(m));
        if self.ip.trim().is_empty() {
            return bad("kortex.ip is empty: give the arm's address (--arm-ip)".into());
        }
        if self.port == 0 {
            return bad("kortex.port must not be 0 (the arm listens on 10000)".into());
        }
        if self.username.is_empty() {
            return bad(format!("kortex.username is empty: set it or {ENV_USER}"));
        }
        if self.password.is_empty() {
            return bad(format!(
                "no password for the arm: set {ENV_PASSWORD} or kortex.password"
            ));
        }
        if !(500..=2000).contains(&self.connection_timeout_ms) {
            return bad(format!(
                "kortex.connection_timeout_ms is {}: it must be 500 to 2000, short enough to \
                 stop a frozen client's arm",
                self.connection_timeout_ms
            ));
        }
        if self.session_timeout_ms < self.connection_timeout_ms || self.session_timeout_ms > 600_000
        {
            return bad(format!(
                "kortex.session_timeout_ms is {}: it must be at least \
                 kortex.connection_timeout_ms ({}) and at most 600000",
                self.session_timeout_ms, self.connection_timeout_ms
            ));
        }
        if !(self.poll_hz.is_finite() && (40.0..=500.0).contains(&self.poll_hz)) {
            return bad(format!(
                "kortex.poll_hz is {}: it must be 40 to 500",
                self.poll_hz
            ));
        }
        if !(100..=10_000).contains(&self.rpc_timeout_ms) {
            return bad(format!(
                "kortex.rpc_timeout_ms is {}: it must be 100 to 10000",
                self.rpc_timeout_ms
            ));
        }
        if !(self.rpc_timeout_ms..=60_000).contains(&self.slow_rpc_timeout_ms) {
            return bad(format!(
                "kortex.slow_rpc_timeout_ms is {}: it must be at least kortex.rpc_timeout_ms \
                 ({}) and at most 60000",
                self.slow_rpc_timeout_ms, self.rpc_timeout_ms
            ));
        }
        if !(50..=1000).contains(&self.command_timeout_ms) {
            return bad(format!(
                "kortex.command_timeout_ms is {}: it must be 50 to 1000",
                self.command_timeout_ms
            ));
        }
        if !(100..=30_000).contains(&self.connect_timeout_ms) {
            return bad(format!(
                "kortex.connect_timeout_ms is {}: it must be 100 to 30000",
                self.connect_timeout_ms
            ));
        }
        if self.reconnect_min_ms < 10
            || self.reconnect_max_ms < self.reconnect_min_ms
            || self.reconnect_max_ms > 60_000
        {
            return bad(format!(
                "kortex.reconnect_min_ms ({}) must be at least 10 and at most \
                 kortex.reconnect_max_ms ({}), which must be at most 60000",
                self.reconnect_min_ms, self.reconnect_max_ms
            ));
        }
        Ok(())
    }

    pub fn address(&self) -> String {
        format!("{}:{}", self.ip, self.port)
    }

    /// How long start-up waits for the first login: a connect and the login's slow calls,
    /// with room for one retry after a refused first attempt.
    pub fn startup_wait(&self) -> Duration {
        Duration::from_millis(
            self.connect_timeout_ms + self.slow_rpc_timeout_ms + self.reconnect_max_ms,
        )
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KortexError {
    #[error("invalid arm configuration: {0}")]
    Config(String),
    #[error("cannot start the arm client: {0}")]
    Spawn(String),
    #[error("not connected to the arm at {address} after {waited_ms} ms: {reason}")]
    NotConnected {
        address: String,
        waited_ms: u64,
        reason: String,
    },
}

pub use crate::arm::link::LinkState;
use crate::arm::link::{Link, LinkSetup, SharedRef, ToClient, lock};

/// The Kortex backend. Dropping it stops the arm, closes the session and ends the client
/// thread (waiting at most about a second).
pub struct KortexArm {
    name: String,
    address: String,
    link: Link,
}

impl KortexArm {
    /// Starts the client thread, which connects in the background; returns at once. Errors
    /// only for an invalid config or a thread that cannot start.
    pub fn spawn(config: KortexConfig) -> Result<KortexArm, KortexError> {
        config.validate()?;
        let address = config.address();
        let setup = LinkSetup {
            thread: "lams-kortex",
            connecting: format!("connecting to {address}"),
            stale_after: Duration::from_millis(2 * config.rpc_timeout_ms),
            stale_what: "no measurement from the arm",
            // The arm's answer to ApplyEmergencyStop is the fault the client records.
            latch_estop: None,
            failed: "the arm client failed",
            stopped: "the arm client has stopped",
        };
        let link = Link::spawn(setup, move |rx, shared| client::run(config, rx, shared))
            .map_err(|e| KortexError::Spawn(e.to_string()))?;
        Ok(KortexArm {
            name: format!("Kinova Gen3 at {address}"),
            address,
            link,
        })
    }

    /// [`spawn`](Self::spawn), then [`wait_connected`](Self::wait_connected): the start-up
    /// path of `lams run --arm kortex`. On failure the client is dropped (it stops trying).
    pub fn connect(config: KortexConfig, timeout: Duration) -> Result<KortexArm, KortexError> {
        let arm = KortexArm::spawn(config)?;
        arm.wait_connected(timeout)?;
        Ok(arm)
    }

    /// Blocks until the link is up or `timeout` has passed: for start-up, before the control
    /// loop runs, so a wrong address or password is reported before the TUI opens.
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), KortexError> {
        self.link
            .wait_up(timeout)
            .map_err(|(waited_ms, reason)| KortexError::NotConnected {
                address: self.address.clone(),
                waited_ms,
                reason,
            })
    }

    pub fn link(&self) -> LinkState {
        self.link.state()
    }
}

impl ArmBackend for KortexArm {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, command: &ArmCommand) -> Result<(), ArmError> {
        self.link.send(command)
    }

    fn poll(&mut self, now: Time) -> Result<ArmState, ArmError> {
        self.link.poll(now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_password_never_shows() {
        let mut c = KortexConfig {
            password: Password::new("hunter2"),
            ..KortexConfig::default()
        };
        assert!(!format!("{c:?}").contains("hunter2"));
        assert!(!format!("{}", c.password).contains("hunter2"));
        let toml = toml::to_string(&c).unwrap();
        assert!(!toml.contains("hunter2") && toml.contains("<redacted>"));
        c.password = Password::default();
        let back: KortexConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn environment_credentials_win_over_the_file() {
        let mut c = KortexConfig::default();
        c.apply_env_with(|k| match k {
            ENV_USER => Some("operator".into()),
            ENV_PASSWORD => Some("s3cret".into()),
            _ => None,
        });
        assert_eq!(c.username, "operator");
        assert_eq!(c.password.expose(), "s3cret");
        // Empty variables do not wipe configured values.
        c.apply_env_with(|_| Some(String::new()));
        assert_eq!(c.username, "operator");
    }

    #[test]
    fn config_parses_with_defaults_and_rejects_what_would_be_unsafe() {
        let c: KortexConfig = toml::from_str("ip = \"10.0.0.5\"\npassword = \"x\"").unwrap();
        assert_eq!(c.port, 10000);
        assert_eq!(c.connection_timeout_ms, 1000);
        assert_eq!(c.session_timeout_ms, 10_000);
        assert_eq!(c.slow_rpc_timeout_ms, 10_000);
        // The old name of the connection timeout still reads.
        let old: KortexConfig =
            toml::from_str("password = \"x\"\ninactivity_timeout_ms = 800").unwrap();
        assert_eq!(old.connection_timeout_ms, 800);
        let short_session = KortexConfig {
            session_timeout_ms: 900,
            ..c.clone()
        };
        assert!(short_session.validate().is_err());
        c.validate().unwrap();
        assert!(toml::from_str::<KortexConfig>("colour = 1").is_err());
        let no_pw = KortexConfig::default();
        let e = no_pw.validate().unwrap_err().to_string();
        assert!(e.contains(ENV_PASSWORD), "{e}");
        let slow = KortexConfig {
            connection_timeout_ms: 60_000,
            ..c.clone()
        };
        assert!(slow.validate().is_err());
        let rare = KortexConfig { poll_hz: 10.0, ..c };
        assert!(rare.validate().is_err());
    }
}
