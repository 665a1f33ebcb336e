//! Test support shared by the integration test files.

pub mod mock_llm;

/// `lams` with a private home, so no user config, rules or logs are read or written, and no
/// key or server from the environment.
#[allow(dead_code)]
pub fn lams(home: &std::path::Path) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_lams"));
    c.env_clear()
        .env("PATH", std::env::var_os("PATH").unwrap_or_default())
        .env("HOME", home)
        .env("XDG_CONFIG_HOME", home.join("config"))
        .env("XDG_DATA_HOME", home.join("data"))
        .env("XDG_STATE_HOME", home.join("state"));
    c
}
