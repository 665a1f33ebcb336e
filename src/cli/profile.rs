//! `lams profile`: the settings profiles, and what each changes from lams' defaults.

use super::config_dir_for;
use crate::core::prompt::Prompts;
use crate::store::profile::{Profile, show};
use clap::Subcommand;
use color_eyre::eyre::Result;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum ProfileCommand {
    /// The profiles: the built-in ones and those in <config dir>/profiles/.
    List {
        /// Config file whose folder holds the user's profiles (default: the XDG config dir).
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
    },
    /// What a profile changes from lams' defaults, setting by setting and why, and which
    /// prompt templates its prompt set replaces.
    Show {
        /// The profile: default, paper, or a file name in <config dir>/profiles/.
        name: String,
        /// Print the prompt set's templates in full, too.
        #[arg(long)]
        prompts: bool,
        /// Config file whose folder holds the user's profiles (default: the XDG config dir).
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
    },
}

pub fn run(command: ProfileCommand) -> Result<()> {
    match command {
        ProfileCommand::List { config } => {
            let dir = config_dir_for(config.as_deref());
            for name in Profile::names(dir.as_deref()) {
                match Profile::load(&name, dir.as_deref()) {
                    Ok(p) => outln!("{name}: {}", p.description),
                    Err(e) => outln!("{name}: cannot be used: {e}"),
                }
            }
            Ok(())
        }
        ProfileCommand::Show {
            name,
            prompts,
            config,
        } => {
            let dir = config_dir_for(config.as_deref());
            let profile = Profile::load(&name, dir.as_deref())?;
            let set = profile
                .config()
                .map_err(color_eyre::eyre::Report::msg)?
                .prompt_set;
            let theirs = Prompts::load(dir.as_deref(), &set)?;
            let ours = Prompts::builtin();
            let names: Vec<&str> = crate::core::prompt::TEMPLATES
                .iter()
                .map(|(n, _)| *n)
                .collect();
            let replaced: Vec<String> = names
                .iter()
                .filter(|n| theirs.template(n) != ours.template(n))
                .map(|n| n.to_string())
                .collect();
            out!("{}", show(&profile, &replaced));
            if prompts {
                for n in names {
                    outln!("\n--- {n}.md (prompt set {set}) ---");
                    out!("{}", theirs.template(n).unwrap_or_default());
                }
            }
            Ok(())
        }
    }
}
