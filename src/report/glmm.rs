//! The paper's GLMM of manual switches across tasks, condition and trial, left to lme4 rather than
//! fitted here: a tidy long-format CSV (one row per trial) and an R script that fits
//! `switches ~ method * trial + task + (1 | participant)` with a Poisson family and prints the
//! condition × trial interaction with its Wald 95 % interval.

use super::log::TrialRecord;
use super::table::csv_field;

/// The CSV's columns: participant, task, method, trial, switches (sorted like the table).
pub fn render_csv(trials: &[TrialRecord]) -> String {
    let mut sorted: Vec<&TrialRecord> = trials.iter().collect();
    sorted.sort_by(|a, b| {
        (&a.id.participant, &a.id.task, a.id.trial, &a.id.method).cmp(&(
            &b.id.participant,
            &b.id.task,
            b.id.trial,
            &b.id.method,
        ))
    });
    let mut out = String::from("participant,task,method,trial,switches\n");
    for t in sorted {
        out.push_str(&format!(
            "{},{},{},{},{}\n",
            csv_field(&t.id.participant),
            csv_field(&t.id.task),
            csv_field(&t.id.method),
            t.id.trial,
            t.metrics.manual_switches
        ));
    }
    out
}

/// The R script beside the CSV.
pub const SCRIPT: &str = r#"# The study's GLMM of manual switches (condition x trial), as in the LAMS paper:
#   glmer(switches ~ method * trial + task + (1 | participant), family = poisson)
# on the trials of two methods (default: lams against static-llm, the reference level).
#
# Run in this folder (needs R and lme4: install.packages("lme4")):
#   Rscript glmm.R                      # lams vs static-llm
#   Rscript glmm.R lams heuristic       # any two methods named in glmm.csv
# The row "method<first>:trial" is the condition x trial interaction (the paper: -1.075,
# p = 0.003, 95 % CI [-1.789, -0.361]).
suppressPackageStartupMessages(library(lme4))
args <- commandArgs(trailingOnly = TRUE)
treatment <- if (length(args) >= 1) args[1] else "lams"
reference <- if (length(args) >= 2) args[2] else "static-llm"
d <- read.csv("glmm.csv", stringsAsFactors = FALSE)
d <- d[d$method %in% c(treatment, reference), ]
if (length(unique(d$method)) < 2) stop("glmm.csv has no trials of both ", treatment, " and ", reference)
d$method <- relevel(factor(d$method), ref = reference)
d$participant <- factor(d$participant)
d$task <- factor(d$task)
d$trial <- as.numeric(d$trial)
fit <- glmer(switches ~ method * trial + task + (1 | participant), data = d, family = poisson)
print(summary(fit))
cat("\nWald 95% confidence intervals of the fixed effects:\n")
print(confint(fit, parm = "beta_", method = "Wald"))
"#;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::log::{TrialId, TrialMetrics};
    use std::path::PathBuf;

    #[test]
    fn one_row_per_trial_in_long_format() {
        let t = |participant: &str, method: &str, trial: u64, switches: u64| TrialRecord {
            file: PathBuf::from("x.jsonl"),
            id: TrialId {
                participant: participant.into(),
                task: "water-pouring".into(),
                layout: Some(0),
                trial,
                method: method.into(),
            },
            metrics: TrialMetrics {
                manual_switches: switches,
                ..TrialMetrics::default()
            },
        };
        let csv = render_csv(&[t("P2", "lams", 1, 4), t("P1", "static-llm", 2, 9)]);
        assert_eq!(
            csv,
            "participant,task,method,trial,switches\n\
             P1,water-pouring,static-llm,2,9\n\
             P2,water-pouring,lams,1,4\n"
        );
        assert!(SCRIPT.contains("glmer(switches ~ method * trial + task + (1 | participant)"));
        assert!(SCRIPT.contains("read.csv(\"glmm.csv\""));
    }
}
