//! The command-line arguments of `lams report`, ready to be flattened into the binary's
//! sub-command enum, and their translation into [`ReportOptions`].

use crate::report::{FontSource, ReportOptions};
use std::path::PathBuf;

/// `lams report LOGS [--out DIR] [--stats] [--width W] [--height H] [--font TTF | --no-png-text]`
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// Folder of session logs (*.jsonl, searched recursively).
    #[arg(value_name = "LOGS")]
    pub logs: PathBuf,
    /// Folder to write report.md, report.csv, trials.csv, switches.svg, switches.png (and
    /// stats.csv) into; created if needed, files in it replaced.
    #[arg(long, short, value_name = "DIR", default_value = "report")]
    pub out: PathBuf,
    /// Wilcoxon signed-rank tests between every pair of methods per task and trial (paired by
    /// participant), Holm-corrected per task and trial.
    #[arg(long)]
    pub stats: bool,
    /// Figure width in pixels.
    #[arg(long, default_value_t = 960, value_parser = clap::value_parser!(u32).range(200..=4000))]
    pub width: u32,
    /// Figure height in pixels.
    #[arg(long, default_value_t = 480, value_parser = clap::value_parser!(u32).range(200..=4000))]
    pub height: u32,
    /// TrueType/OpenType font for the PNG's text (default: a system font such as DejaVu Sans).
    #[arg(long, value_name = "TTF", conflicts_with = "no_png_text")]
    pub font: Option<PathBuf>,
    /// Draw the PNG without text (the SVG always has it).
    #[arg(long)]
    pub no_png_text: bool,
}

impl ReportArgs {
    pub fn options(&self) -> ReportOptions {
        ReportOptions {
            stats: self.stats,
            width: self.width,
            height: self.height,
            font: match (&self.font, self.no_png_text) {
                (_, true) => FontSource::NoText,
                (Some(path), false) => FontSource::File(path.clone()),
                (None, false) => FontSource::System,
            },
        }
    }
}

/// `lams report`: writes the table, figure and statistics and prints what it wrote.
pub fn run(a: ReportArgs) -> color_eyre::eyre::Result<()> {
    let summary = crate::report::report(&a.logs, &a.out, &a.options())
        .map_err(|e| color_eyre::eyre::eyre!(e))?;
    out!("{summary}");
    Ok(())
}
