//! The `lams` binary: the command line, logging to a file, and errors at the edge.

use clap::{Args, Parser, Subcommand, ValueEnum};
use color_eyre::eyre::{Result, WrapErr, eyre};
use lams::config::{self, Config};
use lams::llm::LlmClient;
use lams::oneshot::{self, Situation};
use lams::prompt::Prompts;
use lams::runtime::{self, RunOptions};
use lams::session::switcher::MethodSetup;
use lams::store::learning;
use lams::store::session_log::{LogHeader, SessionLog};
use lams::store::task::Task;
use lams::tui::setup_form::SetupForm;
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
    /// One mode prediction for a stated situation, printed as JSON on stdout.
    Predict(PredictArgs),
    /// Plan a study.
    #[command(subcommand)]
    Study(StudyCommand),
    /// The study's table, figure and statistics from a folder of session logs.
    Report(lams::report::ReportArgs),
    /// The learned rules of a participant and task, without the TUI.
    Rules(lams::rules_cmd::RulesArgs),
    /// A simulated study: simulated participants run the real session in virtual time.
    Bench(BenchArgs),
    /// Replay logged trials' prediction points through other methods and estimate their
    /// manual switches on the same data.
    Shadow(ShadowArgs),
}

#[derive(Args, Clone)]
struct ShadowArgs {
    /// A folder of session logs (searched recursively) or one log.
    #[arg(value_name = "LOGS")]
    logs: PathBuf,
    /// The methods to replay, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lams,static-llm,memory,manual"
    )]
    methods: Vec<String>,
    /// `local`: the llama.cpp server of `scripts/local-llm.sh` (as for run).
    #[arg(long, value_enum, conflicts_with = "llm_url")]
    llm: Option<LlmPreset>,
    #[arg(long, value_name = "URL")]
    llm_url: Option<String>,
    #[arg(long)]
    model: Option<String>,
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
}

#[derive(Args, Clone)]
struct BenchArgs {
    /// Tasks, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "water-pouring,book-storage"
    )]
    tasks: Vec<String>,
    /// Methods, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lams,static-llm,heuristic,grouped"
    )]
    methods: Vec<String>,
    #[arg(long, default_value_t = 3)]
    participants: usize,
    #[arg(long, default_value_t = 3)]
    trials: u32,
    /// Layouts by trial, comma-separated (a different one per trial, as in the study).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    layouts: Vec<usize>,
    /// Folder for the session logs, bench.json, the table and the figure.
    #[arg(long, default_value = "bench")]
    out: PathBuf,
    /// Which LLM the LLM methods ask: the server (--llm-url, as for run), the local llama.cpp
    /// server of `scripts/local-llm.sh`, an instant oracle mock that always answers the needed
    /// mode, or none.
    #[arg(long, value_enum, default_value_t = BenchLlmKind::Server)]
    llm: BenchLlmKind,
    #[arg(long, value_name = "URL")]
    llm_url: Option<String>,
    #[arg(long)]
    model: Option<String>,
    /// Seed of the simulated participants' variation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Variation of the participants' stick deflection (0 to 1).
    #[arg(long, default_value_t = 0.2)]
    noise: f64,
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
enum BenchLlmKind {
    Server,
    Local,
    Oracle,
    None,
}

#[derive(Subcommand)]
enum StudyCommand {
    /// A counterbalanced method order (balanced Latin square) per participant and trial.
    Plan {
        /// How many participants.
        #[arg(long)]
        participants: usize,
        /// The methods to compare, comma-separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "lams,static-llm,heuristic,grouped"
        )]
        methods: Vec<String>,
        /// Trials per task.
        #[arg(long, default_value_t = 3)]
        trials: u32,
        /// Output format.
        #[arg(long, value_enum, default_value_t = PlanFormat::Table)]
        format: PlanFormat,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum PlanFormat {
    Table,
    Csv,
    Json,
}

/// What `run` and `predict` share: where settings, tasks and the LLM come from.
#[derive(Args, Clone)]
struct CommonArgs {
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
    /// Switching method.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(lams::session::switcher::METHODS))]
    method: Option<String>,
    /// Participant id: learned rules are kept per participant and task.
    #[arg(long, default_value = "default")]
    participant: String,
    /// `local`: the llama.cpp server that `scripts/local-llm.sh start` runs on loopback
    /// (port $LAMS_LOCAL_LLM_PORT, default 8080), with no API key.
    #[arg(long, value_enum, conflicts_with = "llm_url")]
    llm: Option<LlmPreset>,
    /// OpenAI-compatible server, e.g. http://127.0.0.1:8080/v1 (default: $OPENAI_BASE_URL,
    /// else the config file, else OpenAI's). The key comes from $OPENAI_API_KEY or
    /// $LAMS_API_KEY_FILE; a server on loopback needs none.
    #[arg(long, value_name = "URL")]
    llm_url: Option<String>,
    /// Model name (default: $LAMS_MODEL, else the config file, else gpt-4o).
    #[arg(long)]
    model: Option<String>,
}

#[derive(Args, Clone)]
struct RunArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Trial number, shown on screen and written to the logs.
    #[arg(long)]
    trial: Option<u32>,
    /// Theme: default-dark, light, high-contrast, or a file name in <config dir>/themes/.
    #[arg(long)]
    theme: Option<String>,
    /// Arm backend (default: the config's `arm`, else the simulated Gen3).
    #[arg(long, value_enum)]
    arm: Option<ArmKind>,
    /// The Kinova arm's address (with --arm kortex); the login comes from LAMS_ARM_USER and
    /// LAMS_ARM_PASSWORD or the config's [kortex] section.
    #[arg(long, value_name = "IP")]
    arm_ip: Option<String>,
    /// Where session logs go (default: $XDG_DATA_HOME/lams/sessions); one JSONL file per trial.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Do not start the trial until the experimenter presses t (t again ends it).
    #[arg(long)]
    wait: bool,
    /// Choose participant, task, layout, trial and method on screen first.
    #[arg(long)]
    setup: bool,
}

#[derive(Args, Clone)]
struct PredictArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// End-effector pose "x,y,z,theta_x,theta_y,theta_z" in cm and degrees (default: the
    /// task's start).
    #[arg(long, value_name = "X,Y,Z,TX,TY,TZ", value_parser = parse_pose, allow_hyphen_values = true)]
    pose: Option<[f64; 6]>,
    /// Gripper position, 0 = open to 1 = closed.
    #[arg(long)]
    gripper: Option<f64>,
    /// The object in the gripper.
    #[arg(long, value_name = "OBJECT")]
    held: Option<String>,
    /// Print the exact prompt on stderr.
    #[arg(long)]
    show_prompt: bool,
}

fn parse_pose(s: &str) -> Result<[f64; 6], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("'{p}': {e}")))
        .collect::<Result<_, _>>()?;
    let arr: [f64; 6] = v
        .try_into()
        .map_err(|v: Vec<f64>| format!("a pose has 6 numbers, not {}", v.len()))?;
    if arr.iter().any(|x| !x.is_finite()) {
        return Err("a pose's numbers must be finite".into());
    }
    Ok(arr)
}

/// A named LLM server.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum LlmPreset {
    /// The llama.cpp server of `scripts/local-llm.sh`, on loopback.
    Local,
}

/// The LLM client for `--llm`, `--llm-url` and `--model` over the environment over the config;
/// an error says why there is none (with `--llm local`, also that nothing listens there).
fn llm_client(
    config: &Config,
    preset: Option<LlmPreset>,
    url: Option<&str>,
    model: Option<&str>,
) -> std::result::Result<LlmClient, String> {
    let env = |n: &str| std::env::var(n).ok();
    let client = match preset {
        Some(LlmPreset::Local) => config.llm.resolve_local(model, env),
        None => config.llm.resolve(url, model, env),
    }
    .and_then(|c| LlmClient::new(c).map_err(|e| e.to_string()))?;
    if preset == Some(LlmPreset::Local) {
        check_local_llm(&client)?;
    }
    Ok(client)
}

/// With `--llm local`: whether the local server listens, and if not, how to start it.
fn check_local_llm(client: &LlmClient) -> std::result::Result<(), String> {
    let url = &client.config().base_url;
    let addr = reqwest::Url::parse(url)
        .ok()
        .and_then(|u| u.socket_addrs(|| None).ok())
        .and_then(|a| a.into_iter().next())
        .ok_or_else(|| format!("{url} is not a loopback address"))?;
    std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_millis(500))
        .map(drop)
        .map_err(|e| {
            format!("no local LLM answers at {url} ({e}); start it with `bash scripts/local-llm.sh start`")
        })
}

#[derive(Clone, Copy, ValueEnum)]
enum ArmKind {
    /// The simulated Gen3.
    Sim,
    /// A real Kinova Gen3 over the Kortex protocol.
    Kortex,
}

fn main() -> Result<()> {
    color_eyre::install()?;
    let cli = Cli::parse();
    let _log = init_logging();
    match cli.command {
        Some(Command::Run(a)) => run(a),
        Some(Command::Predict(a)) => predict(a),
        Some(Command::Rules(mut a)) => {
            if a.task.is_none() {
                let (config, _) = Config::load(None)?;
                a.task = Some(config.task);
            }
            let data = config::data_dir().ok_or_else(|| eyre!("no data folder (is HOME set?)"))?;
            let mut out = std::io::stdout();
            lams::rules_cmd::run(&a, &data, &mut out).map_err(|e| eyre!(e))?;
            Ok(())
        }
        Some(Command::Bench(a)) => bench(a),
        Some(Command::Shadow(a)) => shadow(a),
        Some(Command::Report(a)) => {
            let summary =
                lams::report::report(&a.logs, &a.out, &a.options()).map_err(|e| eyre!(e))?;
            print!("{summary}");
            Ok(())
        }
        Some(Command::Study(StudyCommand::Plan {
            participants,
            methods,
            trials,
            format,
        })) => study_plan(participants, &methods, trials, format),
        None => run(cli.run),
    }
}

/// Settings, task and method resolved from the command line and the config.
struct Resolved {
    config: Config,
    config_dir: Option<PathBuf>,
    task: Task,
    layout: usize,
    method: String,
    method_setup: MethodSetup,
    llm: std::result::Result<LlmClient, String>,
    learning_path: Option<PathBuf>,
    /// Things to tell the user once the screen is up.
    notices: Vec<String>,
}

fn resolve(args: &CommonArgs) -> Result<Resolved> {
    let (config, config_dir) = load_config(args.config.as_deref())?;
    let task_name = args.task.clone().unwrap_or_else(|| config.task.clone());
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
    let method = args.method.clone().unwrap_or_else(|| config.method.clone());
    if !lams::session::switcher::METHODS.contains(&method.as_str()) {
        return Err(eyre!(
            "unknown method '{method}' in the config; methods: {}",
            lams::session::switcher::METHODS.join(", ")
        ));
    }
    let prompts = Prompts::load(config_dir.as_deref())?;
    let mut notices = Vec::new();
    let learning_path =
        config::data_dir().map(|d| learning::path(&d, &args.participant, &task.name));
    let learning = match &learning_path {
        Some(p) => learning::load(p, &task.name).unwrap_or_else(|e| {
            tracing::error!("{e}");
            notices.push(e.to_string());
            Default::default()
        }),
        None => Default::default(),
    };
    let llm = llm_client(
        &config,
        args.llm,
        args.llm_url.as_deref(),
        args.model.as_deref(),
    );
    if let Err(why) = &llm
        && lams::session::switcher::uses_llm(&method)
    {
        tracing::warn!("no LLM: {why}");
        notices.push(format!("No LLM, the mode stays as you set it: {why}"));
    }
    let method_setup = MethodSetup {
        prompts,
        lams: config.lams,
        learning,
        subtasks: task.subtasks.clone(),
    };
    Ok(Resolved {
        config,
        config_dir,
        task,
        layout,
        method,
        method_setup,
        llm,
        learning_path,
        notices,
    })
}

fn run(mut args: RunArgs) -> Result<()> {
    if args.setup {
        let (config, config_dir) = load_config(args.common.config.as_deref())?;
        let tasks: Vec<(String, usize)> = Task::builtin_names()
            .into_iter()
            .filter_map(|n| Task::load(n, config_dir.as_deref()).ok())
            .map(|t| (t.name.clone(), t.layouts.len()))
            .collect();
        let methods = lams::session::switcher::METHODS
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
            args.common.layout.unwrap_or(config.layout),
            args.trial.unwrap_or(1),
            args.common.method.as_deref().unwrap_or(&config.method),
        );
        let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
        let theme_name = args.theme.clone().unwrap_or_else(|| config.theme.clone());
        let theme = Theme::resolve(&theme_name, config_dir.as_deref(), no_color)?;
        let Some(chosen) = runtime::choose(form, &theme)? else {
            return Ok(());
        };
        args.common.participant = chosen.participant.clone();
        args.common.task = Some(chosen.task().to_string());
        args.common.layout = Some(chosen.layout);
        args.common.method = Some(chosen.method().to_string());
        args.trial = Some(chosen.trial);
    }
    let r = resolve(&args.common)?;
    let theme_name = args.theme.unwrap_or_else(|| r.config.theme.clone());
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    let theme = Theme::resolve(&theme_name, r.config_dir.as_deref(), no_color)?;
    let mut config = r.config;
    match args.arm {
        Some(ArmKind::Sim) => config.arm = "sim".into(),
        Some(ArmKind::Kortex) => config.arm = "kortex".into(),
        None => {}
    }
    if let Some(ip) = args.arm_ip {
        config.kortex.ip = ip;
    }
    let log_dir = args
        .log_dir
        .or_else(|| config::data_dir().map(|d| d.join("sessions")));
    let header = LogHeader {
        participant: args.common.participant.clone(),
        task: r.task.name.clone(),
        layout: r.layout,
        trial: args.trial,
        method: r.method.clone(),
    };
    let mut notices = r.notices;
    let session_log = log_dir.and_then(|dir| match SessionLog::create(&dir, &header) {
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
    runtime::run(RunOptions {
        config,
        config_dir: r.config_dir,
        task: r.task,
        layout: r.layout,
        trial: args.trial,
        method: r.method,
        theme,
        method_setup: r.method_setup,
        llm: r.llm,
        learning_path: r.learning_path,
        notices,
        session_log,
        wait_start: args.wait,
    })
    .wrap_err("lams stopped with an error (the arm was stopped)")
}

fn study_plan(
    participants: usize,
    methods: &[String],
    trials: u32,
    format: PlanFormat,
) -> Result<()> {
    check_methods(methods)?;
    if participants == 0 || methods.is_empty() || trials == 0 {
        return Err(eyre!(
            "a plan needs at least one participant, method and trial"
        ));
    }
    let rows = lams::study::plan(methods, participants, trials);
    let square = lams::study::balanced_latin_square(methods.len()).len();
    match format {
        PlanFormat::Table => print!("{}", lams::study::plan_table(&rows, methods.len())),
        PlanFormat::Csv => print!("{}", lams::study::plan_csv(&rows)),
        PlanFormat::Json => println!("{}", serde_json::to_string_pretty(&rows)?),
    }
    if !participants.is_multiple_of(square) {
        eprintln!(
            "lams: {participants} participants do not fill the square's {square} orders evenly; \
             use a multiple of {square} for full counterbalancing"
        );
    }
    Ok(())
}

/// The config (from `path`, else the XDG config dir, else the defaults) and the folder it
/// lives in, where tasks, themes and prompts may be overridden.
fn load_config(path: Option<&Path>) -> Result<(Config, Option<PathBuf>)> {
    let (config, found) = Config::load(path)?;
    let dir = match &found {
        Some(p) if path.is_some() => p.parent().map(Path::to_path_buf),
        _ => config::config_dir(),
    };
    tracing::info!(
        "config: {}",
        found
            .as_deref()
            .map_or("defaults".into(), |p| p.display().to_string())
    );
    Ok((config, dir))
}

fn check_methods(methods: &[String]) -> Result<()> {
    match methods
        .iter()
        .find(|m| !lams::session::switcher::METHODS.contains(&m.as_str()))
    {
        Some(m) => Err(eyre!(
            "unknown method '{m}'; methods: {}",
            lams::session::switcher::METHODS.join(", ")
        )),
        None => Ok(()),
    }
}

fn shadow(a: ShadowArgs) -> Result<()> {
    let (config, config_dir) = load_config(a.config.as_deref())?;
    check_methods(&a.methods)?;
    let files = if a.logs.is_file() {
        vec![a.logs.clone()]
    } else {
        let (files, warnings) = lams::report::find_logs(&a.logs).map_err(|e| eyre!(e))?;
        for w in warnings {
            eprintln!("lams: {w}");
        }
        files
    };
    let uses = a
        .methods
        .iter()
        .any(|m| lams::session::switcher::uses_llm(m));
    let mut oracle: Box<dyn lams::shadow::Oracle> = if uses {
        let client = llm_client(&config, a.llm, a.llm_url.as_deref(), a.model.as_deref())
            .map_err(|why| eyre!("no LLM for the LLM methods: {why}"))?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        Box::new(lams::shadow::Server { client, rt })
    } else {
        Box::new(lams::shadow::NoLlm)
    };
    let setup = MethodSetup {
        prompts: Prompts::load(config_dir.as_deref())?,
        lams: config.lams,
        ..MethodSetup::default()
    };
    let mut trials = Vec::new();
    let mut carried = lams::shadow::Carried::new();
    // A participant's trials in order, so what a method learns carries forward.
    let mut files = files;
    files.sort_by_key(|f| {
        let first = std::fs::read_to_string(f)
            .ok()
            .and_then(|t| t.lines().next().map(str::to_string));
        let v: serde_json::Value = first
            .and_then(|l| serde_json::from_str(&l).ok())
            .unwrap_or_default();
        (
            v["participant"].as_str().unwrap_or_default().to_string(),
            v["task"].as_str().unwrap_or_default().to_string(),
            v["trial"].as_u64().unwrap_or(0),
        )
    });
    for f in files {
        let text = std::fs::read_to_string(&f)?;
        match lams::shadow::replay(
            &f,
            &text,
            &a.methods,
            &setup,
            config_dir.as_deref(),
            oracle.as_mut(),
            &mut carried,
        ) {
            Ok(t) => trials.push(t),
            Err(e) => eprintln!("lams: skipped {}: {e}", f.display()),
        }
    }
    print!("{}", lams::shadow::render(&trials));
    Ok(())
}

fn bench(a: BenchArgs) -> Result<()> {
    use lams::bench::{BenchLlm, BenchOptions};
    let (config, config_dir) = load_config(a.config.as_deref())?;
    check_methods(&a.methods)?;
    let tasks: Vec<Task> = a
        .tasks
        .iter()
        .map(|t| Task::load(t, config_dir.as_deref()))
        .collect::<Result<_, _>>()?;
    for t in &tasks {
        if let Some(bad) = a.layouts.iter().find(|l| **l >= t.layouts.len()) {
            return Err(eyre!(
                "task '{}' has {} layouts; --layouts names {bad}",
                t.name,
                t.layouts.len()
            ));
        }
    }
    if a.participants == 0 || a.trials == 0 || a.layouts.is_empty() || a.methods.is_empty() {
        return Err(eyre!(
            "a bench needs participants, trials, layouts and methods"
        ));
    }
    let llm = match a.llm {
        BenchLlmKind::Oracle => BenchLlm::Oracle,
        BenchLlmKind::None => BenchLlm::None,
        BenchLlmKind::Server | BenchLlmKind::Local => {
            let uses = a
                .methods
                .iter()
                .any(|m| lams::session::switcher::uses_llm(m));
            let local = matches!(a.llm, BenchLlmKind::Local);
            if local && a.llm_url.is_some() {
                return Err(eyre!(
                    "--llm local and --llm-url name two servers; give one"
                ));
            }
            let preset = local.then_some(LlmPreset::Local);
            match llm_client(&config, preset, a.llm_url.as_deref(), a.model.as_deref()) {
                Ok(c) => BenchLlm::Server(Box::new(c)),
                Err(why) if uses => {
                    return Err(eyre!(
                        "no LLM for the LLM methods: {why} (or use --llm oracle)"
                    ));
                }
                Err(_) => BenchLlm::None,
            }
        }
    };
    std::fs::create_dir_all(&a.out)?;
    let prompts = Prompts::load(config_dir.as_deref())?;
    let opts = BenchOptions {
        tasks,
        methods: a.methods,
        participants: a.participants,
        trials: a.trials,
        layouts: a.layouts,
        out: a.out.clone(),
        participant: lams::participant::ParticipantConfig {
            seed: a.seed,
            noise: a.noise.clamp(0.0, 1.0),
            deadzone: config.stick.deadzone,
            ..Default::default()
        },
        llm,
        config: config.clone(),
        setup: MethodSetup {
            prompts,
            lams: config.lams,
            ..MethodSetup::default()
        },
        limit: std::time::Duration::from_secs(900),
    };
    let summary = lams::bench::run(opts, |done, total| {
        let width = 30;
        let filled = done * width / total.max(1);
        eprint!(
            "\r[{}{}] {done}/{total} trials",
            "#".repeat(filled),
            " ".repeat(width - filled)
        );
        if done == total {
            eprintln!();
        }
    })
    .map_err(|e| eyre!(e))?;
    print!("{}", lams::report::render_markdown(&summary.report.table));
    let simulated: f64 = summary.outcomes.iter().map(|o| o.seconds).sum();
    let done = summary.outcomes.iter().filter(|o| o.success).count();
    let cpu = summary.cpu.as_secs_f64().max(1e-9);
    match &summary.latencies {
        None => println!(
            "\n{} trials ({done} completed), {simulated:.0} s simulated in {cpu:.2} s on one core: {:.0} trials per CPU-second, {:.0}x real time",
            summary.outcomes.len(),
            summary.outcomes.len() as f64 / cpu,
            simulated / cpu
        ),
        Some(l) => {
            println!(
                "\n{} trials ({done} completed), {simulated:.0} s simulated in {cpu:.0} s, waiting for the server included",
                summary.outcomes.len(),
            );
            use lams::bench::Latencies;
            println!(
                "server: {}; {}",
                Latencies::describe(&l.predictions, "predictions"),
                Latencies::describe(&l.rule_writes, "rule writes")
            );
        }
    }
    println!(
        "logs, bench.json, the table and the figure are in {}",
        a.out.display()
    );
    Ok(())
}

fn predict(args: PredictArgs) -> Result<()> {
    let r = resolve(&args.common)?;
    for n in &r.notices {
        eprintln!("lams: {n}");
    }
    let situation = Situation {
        task: r.task,
        layout: r.layout,
        pose: args.pose,
        gripper: args.gripper,
        held: args.held,
    };
    let show = args.show_prompt;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let answer = rt
        .block_on(oneshot::predict(
            &situation,
            &r.method,
            &r.method_setup,
            &r.llm,
            |p| {
                if show {
                    eprintln!("--- system ---\n{}\n--- user ---\n{}", p.system, p.user);
                }
            },
        ))
        .map_err(|e| eyre!(e))?;
    println!("{}", serde_json::to_string_pretty(&answer)?);
    Ok(())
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
