//! `lams shadow`: replay logged trials' prediction points through other methods.

use super::{LlmPreset, check_methods, llm_client, load_config};
use crate::core::prompt::Prompts;
use crate::session::methods::MethodSetup;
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
        value_delimiter = ',',
        default_value = "lams,static-llm,memory,manual"
    )]
    pub methods: Vec<String>,
    /// `local`: the llama.cpp server of `scripts/local-llm.sh` (as for run).
    #[arg(long, value_enum, conflicts_with = "llm_url")]
    pub llm: Option<LlmPreset>,
    #[arg(long, value_name = "URL")]
    pub llm_url: Option<String>,
    #[arg(long)]
    pub model: Option<String>,
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
}

pub fn run(a: ShadowArgs) -> Result<()> {
    let (config, config_dir) = load_config(a.config.as_deref())?;
    check_methods(&a.methods)?;
    let files = if a.logs.is_file() {
        vec![a.logs.clone()]
    } else {
        let (files, warnings) = crate::report::find_logs(&a.logs).map_err(|e| eyre!(e))?;
        for w in warnings {
            eprintln!("lams: {w}");
        }
        files
    };
    let uses = a
        .methods
        .iter()
        .any(|m| crate::session::methods::uses_llm(m));
    let mut oracle: Box<dyn crate::study::shadow::Oracle> = if uses {
        let client = llm_client(&config, a.llm, a.llm_url.as_deref(), a.model.as_deref())
            .map_err(|why| eyre!("no LLM for the LLM methods: {why}"))?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        Box::new(crate::study::shadow::Server { client, rt })
    } else {
        Box::new(crate::study::shadow::NoLlm)
    };
    let setup = MethodSetup {
        prompts: Prompts::load(config_dir.as_deref())?,
        lams: config.lams,
        ..MethodSetup::default()
    };
    let mut trials = Vec::new();
    let mut carried = crate::study::shadow::Carried::new();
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
        match crate::study::shadow::replay(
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
    print!("{}", crate::study::shadow::render(&trials));
    Ok(())
}
