//! `lams study`: counterbalanced study plans.

use crate::session::Method;
use crate::study::plan;
use clap::{Subcommand, ValueEnum};
use color_eyre::eyre::{Result, eyre};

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
        PlanFormat::Table => print!("{}", plan::plan_table(&rows, methods.len())),
        PlanFormat::Csv => print!("{}", plan::plan_csv(&rows)),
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
