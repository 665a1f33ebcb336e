//! `lams shadow`: other methods' manual switches on logged trials — from the trials' own live
//! shadow records where they ran live (`lams run --shadow`), else replayed offline through the
//! logged prediction points.

use super::{LlmArgs, load_config};
use crate::session::methods::{Method, MethodSetup};
use crate::session::record::read_header;
use crate::sim::bench::Server;
use crate::sim::lockstep::{Responder, Unanswered};
use crate::sim::shadow::{Carried, Replay, live_methods, render};
use clap::Args;
use color_eyre::eyre::{Result, eyre};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct ShadowArgs {
    /// A folder of session logs (searched recursively) or one log.
    #[arg(value_name = "LOGS")]
    pub logs: PathBuf,
    /// The methods to count, comma-separated. One a log ran live beside the participant's
    /// (`lams run --shadow`) is counted from that log's records, with no LLM call; any other
    /// is replayed offline through the logged prediction points.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lams,static-llm,memory,manual"
    )]
    pub methods: Vec<Method>,
    /// Replay every method offline, also where a log has its live records (the LLM is then
    /// asked again, and may answer otherwise than it did in the study).
    #[arg(long)]
    pub replay: bool,
    #[command(flatten)]
    pub llm: LlmArgs,
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
}

pub fn run(a: ShadowArgs) -> Result<()> {
    let (config, config_dir) = load_config(a.config.as_deref())?;
    let files = if a.logs.is_file() {
        vec![a.logs.clone()]
    } else {
        let (files, warnings) = crate::report::find_logs(&a.logs).map_err(|e| eyre!(e))?;
        for w in warnings {
            eprintln!("lams: {w}");
        }
        files
    };
    // A participant's trials in order, so what a method learns carries forward (a file that is
    // not a log sorts first, and is skipped below with its reason); and which methods each log
    // ran live, so the LLM is needed only for what must be replayed.
    let mut files: Vec<_> = files
        .into_iter()
        .map(|f| {
            let text = std::fs::read_to_string(&f).unwrap_or_default();
            let order = text
                .lines()
                .next()
                .and_then(|l| read_header::<String>(l).ok())
                .map(|s| (s.header.participant, s.header.task, s.header.trial));
            let live = if a.replay {
                Vec::new()
            } else {
                live_methods(&text)
            };
            (order, f, live)
        })
        .collect();
    files.sort_by(|x, y| x.0.cmp(&y.0));
    let replays_llm = a
        .methods
        .iter()
        .any(|m| m.uses_llm() && files.iter().any(|(_, _, live)| !live.contains(m)));
    let mut llm: Box<dyn Responder> = if replays_llm {
        let client = a
            .llm
            .client(&config)
            .map_err(|why| eyre!("no LLM to replay the LLM methods: {why}"))?;
        Box::new(Server::new(client)?)
    } else {
        Box::new(Unanswered)
    };
    let setup = MethodSetup {
        prompts: super::prompts(&config, config_dir.as_deref())?,
        lams: config.lams,
        pitch: config.pitch_up,
        ..MethodSetup::default()
    };
    let replay = Replay {
        methods: &a.methods,
        setup: &setup,
        config_dir: config_dir.as_deref(),
        offline_only: a.replay,
    };
    let mut trials = Vec::new();
    let mut carried = Carried::new();
    for (_, f, _) in files {
        let text = std::fs::read_to_string(&f)?;
        match replay.trial(&f, &text, llm.as_mut(), &mut carried) {
            Ok(t) => {
                if t.unreadable > 0 {
                    eprintln!(
                        "lams: {}: {} shadow record(s) could not be read (a torn line, or a \
                         method this lams does not know); its live counts may be short by them",
                        f.display(),
                        t.unreadable
                    );
                }
                trials.push(t)
            }
            Err(e) => eprintln!("lams: skipped {}: {e}", f.display()),
        }
    }
    out!("{}", render(&trials));
    Ok(())
}
