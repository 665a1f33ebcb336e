//! `lams study`: counterbalanced study plans, and a participant's whole study run from one
//! command (`lams study run`).

use super::{ArmArgs, CommonArgs, ConsoleArgs, LlmArgs, load_config_with, resolve_with};
use crate::core::task::Task;
use crate::runtime::attach::Server;
use crate::runtime::engine::Trial;
use crate::runtime::study::StudyRun;
use crate::runtime::{self, RunOptions};
use crate::session::Method;
use crate::session::Setup;
use crate::store::config;
use crate::study::plan;
use crate::study::preflight::{self, Check};
use crate::study::runner::Study;
use crate::study::schedule::{ScheduledTrial, StudyTask, schedule};
use crate::tui::theme::Theme;
use clap::{Args, Subcommand, ValueEnum};
use color_eyre::eyre::{Result, WrapErr, eyre};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum StudyCommand {
    /// A counterbalanced method order (balanced Latin square) per participant and trial.
    Plan {
        /// How many participants.
        #[arg(long)]
        participants: usize,
        /// The methods to compare, comma-separated.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "lams,static-llm,heuristic,grouped"
        )]
        methods: Vec<Method>,
        /// Trials per task.
        #[arg(long, default_value_t = 3)]
        trials: u32,
        /// Output format.
        #[arg(long, value_enum, default_value_t = PlanFormat::Table)]
        format: PlanFormat,
    },
    /// Run a participant's whole study: every task, trial and method in the plan's order, with
    /// the experimenter's screen between trials and the questionnaire after each task's last
    /// trial. Running it again resumes where the logs say. Before a run's first trial it checks
    /// the arm, the LLM (the flags below name it; without them, the environment's or the
    /// config's, else gpt-4o at OpenAI), the log folder, the consoles' socket and the plan.
    Run(Box<StudyRunArgs>),
}

#[derive(Args, Clone)]
pub struct StudyRunArgs {
    /// The participant, as the plan names them (P01, P02, …).
    #[arg(long)]
    pub participant: String,
    /// A plan file (`lams study plan --format json`); without it, the plan of
    /// --participants, --methods and --trials.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["participants", "methods", "trials"])]
    pub plan: Option<PathBuf>,
    /// Participants in the study (the plan counterbalances over them).
    #[arg(long, default_value_t = 10)]
    pub participants: usize,
    /// The methods compared, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lams,static-llm,heuristic,grouped"
    )]
    pub methods: Vec<Method>,
    /// Trials per task (trial t on layout t-1).
    #[arg(long, default_value_t = 3)]
    pub trials: u32,
    /// The tasks, in order, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "water-pouring,book-storage"
    )]
    pub tasks: Vec<String>,
    /// Where the session logs go (default: $XDG_DATA_HOME/lams/sessions).
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// Show the method on the screens from the start (the participant then sees it too).
    #[arg(long)]
    pub not_blind: bool,
    /// Theme, as for run.
    #[arg(long)]
    pub theme: Option<String>,
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Config file (default: $XDG_CONFIG_HOME/lams/config.toml if it exists).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// Settings profile, as for run (`paper` runs the study system as published).
    #[arg(long, value_name = "NAME")]
    pub profile: Option<String>,
    #[command(flatten)]
    pub llm: LlmArgs,
    /// Methods to run beside each LAMS trial, comma-separated, as the paper's shadow mode did
    /// (see `lams run --shadow`); none of the plan's methods, whose learning files they would
    /// share.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "METHODS")]
    pub shadow: Vec<Method>,
    #[command(flatten)]
    pub consoles: ConsoleArgs,
    #[command(flatten)]
    pub input: super::devices::InputArgs,
    /// No terminal: the experimenter's screen between trials is on the consoles only (`lams
    /// attach`), the participant drives and answers the questionnaire with their input device
    /// (its confirm, back and choose commands). SIGTERM, SIGHUP or SIGINT pause the study.
    #[arg(long, conflicts_with = "no_attach")]
    pub headless: bool,
    /// Unattended (with --headless): each next trial starts by itself SECS after the study
    /// screen comes up, unless a console chose first or a stop holds; a failed pre-flight check
    /// pauses the study instead, and the run ends once every trial is settled.
    #[arg(long, value_name = "SECS", requires = "headless")]
    pub auto_start: Option<f64>,
    /// Unattended (with --headless): a trial ends by itself SECS after its task is complete,
    /// as the experimenter would end it.
    #[arg(long, value_name = "SECS", requires = "headless")]
    pub auto_end: Option<f64>,
}

/// A pause of `flag`'s seconds, refused when it is not one.
fn seconds(flag: &str, secs: Option<f64>) -> Result<Option<std::time::Duration>> {
    secs.map(|s| {
        std::time::Duration::try_from_secs_f64(s)
            .map_err(|_| eyre!("{flag} {s}: give a number of seconds, 0 or more"))
    })
    .transpose()
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PlanFormat {
    Table,
    Csv,
    Json,
}

pub fn run(command: StudyCommand) -> Result<()> {
    match command {
        StudyCommand::Plan {
            participants,
            methods,
            trials,
            format,
        } => study_plan(participants, &methods, trials, format),
        StudyCommand::Run(args) => study_run(*args),
    }
}

/// `lams study run`: the plan, the participant's schedule and the study's settings; the
/// study's round of screens and trials is `runtime::study::run`'s.
fn study_run(a: StudyRunArgs) -> Result<()> {
    // The consoles stay attached across the study's trials and screens.
    let mut consoles = a.consoles.start()?;
    let (config, config_dir) = load_config_with(a.config.as_deref(), a.profile.as_deref())?;
    let rows: Vec<plan::PlanRow> = match &a.plan {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .wrap_err_with(|| format!("cannot read the plan {}", path.display()))?;
            plan::read_plan(path, &text)?
        }
        None => {
            if a.participants == 0 || a.methods.is_empty() || a.trials == 0 {
                return Err(eyre!(
                    "a study needs at least one participant, method and trial"
                ));
            }
            plan::plan(&a.methods, a.participants, a.trials)
        }
    };
    if !a.shadow.is_empty() {
        let planned = |m: Method| rows.iter().any(|r| r.order.contains(&m));
        if !planned(Method::Lams) {
            return Err(eyre!(
                "--shadow: shadow methods run beside the LAMS trials, and this plan has none"
            ));
        }
        if let Some(m) = a.shadow.iter().find(|m| planned(**m)) {
            return Err(eyre!(
                "--shadow {m}: {m} is one of the plan's methods; as a shadow it would share its \
                 learning file"
            ));
        }
    }
    let tasks: Vec<Task> = a
        .tasks
        .iter()
        .map(|t| Task::load(t, config_dir.as_deref()))
        .collect::<Result<_, _>>()?;
    let trials = rows.iter().map(|r| r.trial).max().unwrap_or(0);
    let slots: Vec<StudyTask> = tasks
        .iter()
        .map(|t| StudyTask {
            name: t.name.clone(),
            layouts: (0..trials as usize)
                .map(|i| i % t.layouts.len().max(1))
                .collect(),
        })
        .collect();
    let schedule = schedule(&rows, &a.participant, &slots)?;
    let log_dir = a
        .log_dir
        .clone()
        .or_else(|| config::data_dir().map(|d| d.join("sessions")))
        .ok_or_else(|| eyre!("no data folder for the logs (is HOME set?); give --log-dir"))?;
    // What the methods learn must be kept between trials.
    if config::data_dir().is_none() {
        return Err(eyre!("no data folder for learning (is HOME set?)"));
    }
    let theme = super::theme(a.theme.as_deref(), &config, config_dir.as_deref())?;
    let study = Study::new(&a.participant, schedule, &log_dir).with_settings(config.log_settings());
    let mut arm_config = config.clone();
    a.arm.apply(&mut arm_config);
    let inputs = a.input.resolve(&mut arm_config, config_dir.as_deref())?;
    let auto_start = seconds("--auto-start", a.auto_start)?;
    let end_after_task = seconds("--auto-end", a.auto_end)?;
    if auto_start.is_some() && arm_config.arm.is_real() {
        return Err(eyre!(
            "--auto-start: a real arm is brought back to the start by hand between trials; \
             unattended studies run on the simulated arm"
        ));
    }
    let headless = a
        .headless
        .then_some(crate::runtime::study::Headless { auto_start });
    let trials = StudyTrials {
        args: &a,
        study: &study,
        theme: &theme,
        console_notices: &consoles.notices,
        inputs: &inputs,
        end_after_task,
        unattended: auto_start.is_some(),
    };
    runtime::study::run(
        StudyRun {
            study: &study,
            tasks: &tasks,
            config: &arm_config,
            theme: &theme,
            blind: !a.not_blind,
            inputs: &inputs,
            headless,
        },
        consoles.server.as_mut(),
        |trial| llm_check(&a, &study, trial),
        |trial, task, blind, server| trials.run(trial, task, blind, server),
    )
}

/// The pre-flight's LLM check before `trial`: `None` when no trial of the participant's asks an
/// LLM; else the server and model the flags, the environment and the config name, and one test
/// prediction at the start of `trial`'s task and layout, by `trial`'s method if it asks an LLM,
/// else by the first of the schedule's methods that does (with its learned rules).
fn llm_check(a: &StudyRunArgs, study: &Study, trial: &ScheduledTrial) -> Option<Check> {
    let method = if trial.method.uses_llm() {
        trial.method
    } else {
        study
            .schedule
            .iter()
            .map(|t| t.method)
            .find(|m| m.uses_llm())?
    };
    let common = CommonArgs {
        config: a.config.clone(),
        task: Some(trial.task.clone()),
        layout: Some(super::LayoutArg::Number(trial.layout)),
        layout_seed: 0,
        method: Some(method),
        participant: trial.participant.clone(),
        profile: a.profile.clone(),
        llm: a.llm.clone(),
    };
    let r = match resolve_with(&common, |data, task, method| {
        Study::learning_path(data, &trial.participant, &task.name, method)
    }) {
        Ok(r) => r,
        Err(e) => return Some(preflight::no_llm(&format!("{e:#}"))),
    };
    let client = match &r.llm {
        Ok(client) => client,
        Err(why) => return Some(preflight::no_llm(&why.to_string())),
    };
    let situation = super::predict::Situation {
        task: r.task,
        layout: r.layout,
        pose: None,
        gripper: None,
        held: None,
    };
    let c = client.config();
    Some(
        match super::predict::start_prompt(&situation, method, &r.method_setup) {
            Ok(Some(prompt)) => runtime::preflight::llm(client, &prompt),
            Ok(None) => preflight::llm(
                &c.base_url,
                &c.model,
                &Err(format!("{method} asks nothing at the task's start")),
            ),
            Err(e) => preflight::llm(&c.base_url, &c.model, &Err(e.to_string())),
        },
    )
}

/// What every trial of the study is run with.
struct StudyTrials<'a> {
    args: &'a StudyRunArgs,
    study: &'a Study,
    theme: &'a Theme,
    /// Where the consoles attach, for the status line.
    console_notices: &'a [String],
    inputs: &'a crate::input::InputOptions,
    /// Unattended: how long after its task is complete a trial ends by itself.
    end_after_task: Option<std::time::Duration>,
    /// Unattended: a trial starts as soon as it is chosen (nobody presses t).
    unattended: bool,
}

impl StudyTrials<'_> {
    /// One trial of the study through the live runtime, on its own log and its method's
    /// learning.
    fn run(
        &self,
        trial: &ScheduledTrial,
        task: &Task,
        blind: bool,
        server: Option<&mut Server>,
    ) -> Result<runtime::Ending> {
        let a = self.args;
        let common = CommonArgs {
            config: a.config.clone(),
            task: Some(task.name.clone()),
            layout: Some(super::LayoutArg::Number(trial.layout)),
            layout_seed: 0,
            method: Some(trial.method),
            participant: trial.participant.clone(),
            profile: a.profile.clone(),
            llm: a.llm.clone(),
        };
        let r = resolve_with(&common, |data, task, method| {
            Study::learning_path(data, &trial.participant, &task.name, method)
        })?;
        let mut config = r.config;
        a.arm.apply(&mut config);
        // The mapping's mode, checked once before the study began.
        let _ = a.input.resolve(&mut config, r.config_dir.as_deref());
        let mut notices = r.notices;
        notices.extend_from_slice(self.console_notices);
        notices.extend(config.input_notices());
        // As in the paper: the shadow methods run beside LAMS.
        let shadows = if trial.method == Method::Lams {
            super::run::shadows(
                &a.shadow,
                trial.method,
                &trial.participant,
                &r.task,
                &mut notices,
            )?
        } else {
            Vec::new()
        };
        let log = self.study.create_log(trial)?;
        tracing::info!("study trial {}: {}", trial.number, log.path().display());
        runtime::run(
            RunOptions {
                trial: Trial {
                    setup: Setup {
                        trial: Some(trial.trial),
                        ..Setup::new(r.task, trial.layout, &config)
                    },
                    method: trial.method,
                    method_setup: r.method_setup,
                    llm: r.llm,
                    learning_path: r.learning_path,
                    session_log: Some(log),
                    shadows,
                },
                config,
                theme: self.theme.clone(),
                notices,
                wait_start: !self.unattended,
                blind,
                end_with_trial: true,
                headless: a.headless,
                inputs: self.inputs.clone(),
                end_after_task: self.end_after_task,
                study: Some(format!(
                    "{} · trial {} of {}",
                    trial.participant,
                    trial.number,
                    self.study.schedule.len()
                )),
            },
            server,
        )
        .wrap_err("lams stopped with an error (the arm was stopped)")
    }
}

fn study_plan(
    participants: usize,
    methods: &[Method],
    trials: u32,
    format: PlanFormat,
) -> Result<()> {
    if participants == 0 || methods.is_empty() || trials == 0 {
        return Err(eyre!(
            "a plan needs at least one participant, method and trial"
        ));
    }
    let rows = plan::plan(methods, participants, trials);
    let square = plan::balanced_latin_square(methods.len()).len();
    match format {
        PlanFormat::Table => out!("{}", plan::plan_table(&rows, methods.len())),
        PlanFormat::Csv => out!("{}", plan::plan_csv(&rows)),
        PlanFormat::Json => outln!("{}", serde_json::to_string_pretty(&rows)?),
    }
    if !participants.is_multiple_of(square) {
        eprintln!(
            "lams: {participants} participants do not fill the square's {square} orders evenly; \
             use a multiple of {square} for full counterbalancing"
        );
    }
    Ok(())
}
