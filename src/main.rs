//! The `lams` binary: the command line, logging to a file, and errors at the edge.

use clap::{Args, Parser, Subcommand, ValueEnum};
use color_eyre::eyre::{Result, WrapErr, eyre};
use lams::config::{self, Config};
use lams::runtime::{self, RunOptions};
use lams::store::task::Task;
use lams::tui::theme::Theme;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "lams",
    version,
    about = "Assistive robot teleoperation with LLM-driven automatic mode switching",
    long_about = "Drive a robot arm with a 2-axis joystick or the keyboard, switching modes with the \
                  D-pad or X. Runs on the simulated Kinova Gen3 by default.\n\n\
                  Logs go to $XDG_STATE_HOME/lams/lams.log (~/.local/state/lams/lams.log).",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Drive the arm in the terminal UI (the default).
    Run(RunArgs),
}

#[derive(Args, Clone)]
struct RunArgs {
    /// Config file (default: $XDG_CONFIG_HOME/lams/config.toml if it exists).
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
    /// Task: a built-in name (water-pouring, book-storage), a name in <config dir>/tasks/, or a
    /// path to a task file.
    #[arg(long)]
    task: Option<String>,
    /// Study layout of the task (0-based).
    #[arg(long)]
    layout: Option<usize>,
    /// Trial number, shown on screen and written to the logs.
    #[arg(long)]
    trial: Option<u32>,
    /// Switching method.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(lams::session::switcher::METHODS))]
    method: Option<String>,
    /// Theme: default-dark, light, high-contrast, or a file name in <config dir>/themes/.
    #[arg(long)]
    theme: Option<String>,
    /// Arm backend.
    #[arg(long, value_enum, default_value_t = ArmKind::Sim)]
    arm: ArmKind,
}

#[derive(Clone, Copy, ValueEnum)]
enum ArmKind {
    /// The simulated Gen3.
    Sim,
}

fn main() -> Result<()> {
    color_eyre::install()?;
    let cli = Cli::parse();
    let args = match cli.command {
        Some(Command::Run(a)) => a,
        None => cli.run,
    };
    let _log = init_logging();
    run(args)
}

fn run(args: RunArgs) -> Result<()> {
    let (config, config_path) = Config::load(args.config.as_deref())?;
    let config_dir = match &config_path {
        Some(p) if args.config.is_some() => p.parent().map(Path::to_path_buf),
        _ => config::config_dir(),
    };
    tracing::info!(
        "config: {}",
        config_path
            .as_deref()
            .map_or("defaults".into(), |p| p.display().to_string())
    );
    let task_name = args.task.unwrap_or_else(|| config.task.clone());
    let task = Task::load(&task_name, config_dir.as_deref())?;
    let layout = args.layout.unwrap_or(config.layout);
    if layout >= task.layouts.len() {
        return Err(eyre!(
            "task '{}' has {} layouts (0 to {}); --layout {layout} is out of range",
            task.name,
            task.layouts.len(),
            task.layouts.len().saturating_sub(1)
        ));
    }
    let method = args.method.unwrap_or_else(|| config.method.clone());
    if !lams::session::switcher::METHODS.contains(&method.as_str()) {
        return Err(eyre!(
            "unknown method '{method}' in the config; methods: {}",
            lams::session::switcher::METHODS.join(", ")
        ));
    }
    let theme_name = args.theme.unwrap_or_else(|| config.theme.clone());
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    let theme = Theme::resolve(&theme_name, config_dir.as_deref(), no_color)?;
    match args.arm {
        ArmKind::Sim => {}
    }
    runtime::run(RunOptions {
        config,
        config_dir,
        task,
        layout,
        trial: args.trial,
        method,
        theme,
    })
    .wrap_err("lams stopped with an error (the arm was stopped)")
}

/// Logs go to a file, never to the screen (the screen is the TUI).
fn init_logging() -> Option<()> {
    use tracing_subscriber::EnvFilter;
    let dir = config::state_dir()?;
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!(
            "lams: cannot create the log folder {}: {e}; logging is off",
            dir.display()
        );
        return None;
    }
    let path = dir.join("lams.log");
    let file = match std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
    {
        Ok(f) => f,
        Err(e) => {
            eprintln!(
                "lams: cannot open the log file {}: {e}; logging is off",
                path.display()
            );
            return None;
        }
    };
    let filter = EnvFilter::try_from_env("LAMS_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_writer(std::sync::Mutex::new(file))
        .with_ansi(false)
        .with_env_filter(filter)
        .init();
    Some(())
}
