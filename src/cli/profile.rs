//! `lams profile`: the settings profiles, and what each changes from lams' defaults.

use super::config_dir_for;
use crate::core::prompt::Prompts;
use crate::store::config::Config;
use crate::store::profile::Profile;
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
                let checked = Profile::load(&name, dir.as_deref())
                    .map_err(Into::into)
                    .and_then(|p| Config::of_profile(&p).map(|_| p));
                match checked {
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
            let config = Config::of_profile(&profile)?;
            let set = config.prompt_set.clone();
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
            out!("{}", show(&profile, &config, &replaced));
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

/// `lams profile show`: what the profile is, each setting it changes with lams' default and
/// why (`config` is the profile's settings over lams' defaults), and the prompt templates its
/// prompt set replaces.
pub fn show(profile: &Profile, config: &Config, templates: &[String]) -> String {
    let mut s = format!(
        "profile {}: {}\nfrom: {}\n",
        profile.name,
        profile.description,
        profile.source()
    );
    let diffs = config.differences();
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

    #[test]
    fn show_lists_each_change_with_its_default_and_why() {
        let p = Profile::load("paper", None).unwrap();
        let text = show(&p, &Config::of_profile(&p).unwrap(), &["predict".into()]);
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
}
