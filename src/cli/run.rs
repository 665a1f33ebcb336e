//! `lams run` (the default): the terminal UI on the simulated or a real arm, with the
//! experimenter's consoles (`lams attach`) beside it, or headless with the consoles only.

use super::{ArmArgs, CommonArgs, ConsoleArgs, load_config, resolve};
use crate::core::learning::Learning;
use crate::core::task::Task;
use crate::runtime::engine::ShadowOptions;
use crate::runtime::engine::Trial;
use crate::runtime::{self, RunOptions};
use crate::session::Method;
use crate::session::Setup;
use crate::session::record::LogHeader;
use crate::store::session_log::SessionLog;
use crate::store::{config, learning};
use crate::tui::setup_form::SetupForm;
use clap::Args;
use color_eyre::eyre::{Result, WrapErr, eyre};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Trial number, shown on screen and written to the logs.
    #[arg(long)]
    pub trial: Option<u32>,
    /// Theme: default-dark, light, high-contrast, or a file name in <config dir>/themes/.
    #[arg(long)]
    pub theme: Option<String>,
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Where session logs go (default: $XDG_DATA_HOME/lams/sessions); one JSONL file per trial.
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// Do not start the trial until the experimenter presses t (t again ends it).
    #[arg(long)]
    pub wait: bool,
    /// Choose participant, task, layout, trial and method on screen first.
    #[arg(long)]
    pub setup: bool,
    /// Methods to run beside the live one, comma-separated, as the paper's shadow mode did: at
    /// each prediction point each decides on the same state (its LLM calls run beside the live
    /// method's, never delaying them), and where the participant's next movement uses an action
    /// its mode lacks, a correction is counted and logged for it and fed to its learning, kept
    /// in its own file (<task>_<method>.json beside the live method's).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "METHODS")]
    pub shadow: Vec<Method>,
    #[command(flatten)]
    pub consoles: ConsoleArgs,
    /// No terminal: the participant drives with the gamepad, and the experimenter's consoles
    /// (`lams attach`) are the only screens (for a lab that shows the participant's display
    /// some other way). Ctrl-C, SIGTERM or SIGHUP end it.
    #[arg(long, conflicts_with_all = ["no_attach", "setup"])]
    pub headless: bool,
    #[command(flatten)]
    pub input: super::devices::InputArgs,
}

/// The shadow methods of `--shadow` beside the live method `live`, each starting from the
/// learning in its own file (`store::learning::method_path`). A file that cannot be read is
/// told in `notices`, and that method starts from nothing; a method listed twice runs once.
pub fn shadows(
    methods: &[Method],
    live: Method,
    participant: &str,
    task: &Task,
    notices: &mut Vec<String>,
) -> Result<Vec<ShadowOptions>> {
    let mut chosen: Vec<Method> = Vec::new();
    for &m in methods {
        if m == live {
            return Err(eyre!(
                "--shadow {m}: {m} is the live method; shadow methods run beside it"
            ));
        }
        if !chosen.contains(&m) {
            chosen.push(m);
        }
    }
    if !chosen.is_empty() {
        let names: Vec<&str> = chosen.iter().map(|m| m.name()).collect();
        notices.push(format!(
            "Shadow methods beside this trial: {} (their counts go to the session log)",
            names.join(", ")
        ));
    }
    let data = config::data_dir();
    Ok(chosen
        .into_iter()
        .map(|method| {
            let learning_path = data
                .as_deref()
                .map(|d| learning::method_path(d, participant, &task.name, method));
            let learning = learning_path
                .as_deref()
                .map_or_else(Learning::default, |p| {
                    learning::load(p, &task.name).unwrap_or_else(|e| {
                        tracing::error!("{e}");
                        notices.push(format!("Shadow {method}: {e}"));
                        Learning::default()
                    })
                });
            ShadowOptions {
                method,
                learning,
                learning_path,
            }
        })
        .collect())
}

pub fn run(mut args: RunArgs) -> Result<()> {
    // Refused before anything else when the socket's place is not private or in use.
    let mut consoles = args.consoles.start()?;
    if args.setup {
        let (config, config_dir) = load_config(args.common.config.as_deref())?;
        let tasks: Vec<(String, usize)> = Task::builtin_names()
            .into_iter()
            .filter_map(|n| Task::load(n, config_dir.as_deref()).ok())
            .map(|t| (t.name.clone(), t.layouts.len()))
            .collect();
        let methods = crate::session::Method::ALL
            .iter()
            .map(|m| m.to_string())
            .collect();
        let form = SetupForm::new(
            tasks,
            methods,
            // The default id is for runs outside a study: ask for a real one.
            if args.common.participant == "default" {
                ""
            } else {
                &args.common.participant
            },
            args.common.task.as_deref().unwrap_or(&config.task),
            match args.common.layout {
                Some(super::LayoutArg::Number(n)) => n,
                _ => config.layout,
            },
            args.trial.unwrap_or(1),
            args.common.method.unwrap_or(config.method).name(),
        );
        let theme = super::theme(args.theme.as_deref(), &config, config_dir.as_deref())?;
        let Some(chosen) = runtime::choose(form, &theme)? else {
            return Ok(());
        };
        args.common.participant = chosen.participant.clone();
        args.common.task = Some(chosen.task().to_string());
        args.common.layout = Some(super::LayoutArg::Number(chosen.layout));
        args.common.method = Some(chosen.method().parse()?);
        args.trial = Some(chosen.trial);
    }
    let r = resolve(&args.common)?;
    let theme = super::theme(args.theme.as_deref(), &r.config, r.config_dir.as_deref())?;
    let mut config = r.config;
    args.arm.apply(&mut config);
    let inputs = args.input.resolve(&mut config, r.config_dir.as_deref())?;
    let log_dir = args
        .log_dir
        .or_else(|| config::data_dir().map(|d| d.join("sessions")));
    let header = LogHeader {
        participant: args.common.participant.clone(),
        task: r.task.name.clone(),
        layout: r.layout,
        trial: args.trial,
        method: r.method,
        drawn: r.drawn,
    };
    let mut notices = consoles.notices.clone();
    notices.extend(r.notices);
    notices.extend(config.input_notices());
    let shadows = shadows(
        &args.shadow,
        r.method,
        &args.common.participant,
        &r.task,
        &mut notices,
    )?;
    if let Err(why) = &r.llm
        && !r.method.uses_llm()
        && shadows.iter().any(|s| s.method.uses_llm())
    {
        notices.push(format!("No LLM for the shadow methods: {why}"));
    }
    let (folders, stem) = header.filing();
    let settings = config.log_settings();
    let create = |dir: &std::path::Path| {
        SessionLog::create(dir, folders, &stem, |t| header.start(t, &settings))
    };
    let session_log = log_dir.and_then(|dir| match create(&dir) {
        Ok(log) => {
            tracing::info!("session log: {}", log.path().display());
            Some(log)
        }
        Err(e) => {
            notices.push(format!(
                "No session log: cannot write in {}: {e}",
                dir.display()
            ));
            None
        }
    });
    runtime::run(
        RunOptions {
            trial: Trial {
                setup: Setup {
                    trial: args.trial,
                    ..Setup::new(r.task, r.layout, &config)
                },
                method: r.method,
                method_setup: r.method_setup,
                llm: r.llm,
                learning_path: r.learning_path,
                session_log,
                shadows,
            },
            config,
            theme,
            notices,
            wait_start: args.wait,
            blind: false,
            end_with_trial: false,
            headless: args.headless,
            study: None,
            inputs,
            end_after_task: None,
        },
        consoles.server.as_mut(),
    )
    .wrap_err("lams stopped with an error (the arm was stopped)")?;
    Ok(())
}
