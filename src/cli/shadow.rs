//! `lams shadow`: replay logged trials' prediction points through other methods.

use super::{LlmArgs, load_config};
use crate::session::methods::{Method, MethodSetup};
use crate::session::record::read_header;
use crate::study::bench::Server;
use crate::study::lockstep::{NoLlm, Responder};
use crate::study::shadow::{Carried, render, replay};
use clap::Args;
use color_eyre::eyre::{Result, eyre};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct ShadowArgs {
    /// A folder of session logs (searched recursively) or one log.
    #[arg(value_name = "LOGS")]
    pub logs: PathBuf,
    /// The methods to replay, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lams,static-llm,memory,manual"
    )]
    pub methods: Vec<Method>,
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
    let mut llm: Box<dyn Responder> = if a.methods.iter().any(|m| m.uses_llm()) {
        let client = a
            .llm
            .client(&config)
            .map_err(|why| eyre!("no LLM for the LLM methods: {why}"))?;
        Box::new(Server::new(client)?)
    } else {
        Box::new(NoLlm)
    };
    let setup = MethodSetup {
        prompts: super::prompts(&config, config_dir.as_deref())?,
        lams: config.lams,
        ..MethodSetup::default()
    };
    let mut trials = Vec::new();
    let mut carried = Carried::new();
    // A participant's trials in order, so what a method learns carries forward (a file that is
    // not a log sorts first, and is skipped below with its reason).
    let mut files = files;
    files.sort_by_cached_key(|f| {
        let first = std::fs::read_to_string(f)
            .ok()
            .and_then(|t| t.lines().next().map(str::to_string));
        first
            .and_then(|l| read_header::<String>(&l).ok())
            .map(|s| (s.header.participant, s.header.task, s.header.trial))
    });
    for f in files {
        let text = std::fs::read_to_string(&f)?;
        match replay(
            &f,
            &text,
            &a.methods,
            &setup,
            config_dir.as_deref(),
            llm.as_mut(),
            &mut carried,
        ) {
            Ok(t) => trials.push(t),
            Err(e) => eprintln!("lams: skipped {}: {e}", f.display()),
        }
    }
    print!("{}", render(&trials));
    Ok(())
}
