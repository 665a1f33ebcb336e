//! `lams attach`: the experimenter's console on the session that runs on this machine.

use super::load_config;
use crate::runtime::attach::console::{self, Ended};
use crate::runtime::attach::place::DEFAULT_NAME;
use crate::runtime::attach::{Place, PlaceError};
use clap::Args;
use color_eyre::eyre::{Result, eyre};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct AttachArgs {
    /// The session's name, as `lams run --socket NAME` gave it.
    #[arg(long, value_name = "NAME", default_value = DEFAULT_NAME)]
    pub socket: String,
    /// Theme: default-dark, light, high-contrast, or a file name in <config dir>/themes/.
    #[arg(long)]
    pub theme: Option<String>,
    /// Config file (default: $XDG_CONFIG_HOME/lams/config.toml if it exists): the theme and
    /// the keyboard's timings.
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
}

pub fn run(a: AttachArgs) -> Result<()> {
    let (config, config_dir) = load_config(a.config.as_deref())?;
    let theme = super::theme(a.theme.as_deref(), &config, config_dir.as_deref())?;
    let place = Place::find(&a.socket).map_err(|e| match e {
        PlaceError::NoSession { .. } => eyre!(
            "{e}; start one on this machine, as this user, with `lams run` or `lams study run`"
        ),
        e => eyre!(e),
    })?;
    match console::run(&place, &theme, &config.keyboard)? {
        Ended::Detached => eprintln!("lams: console closed; the session goes on"),
        Ended::Closed(reason) => eprintln!("lams: the session closed this console: {reason}"),
    }
    Ok(())
}
