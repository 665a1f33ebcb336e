//! `lams bench`: simulated studies in virtual time are repeatable, write logs the report
//! reads, and show learning where the method learns.

use lams::core::task::Task;
use lams::session::methods::{Method, MethodSetup};
use lams::store::config::Config;
use lams::study::bench::{BenchLlm, BenchOptions, TrialOutcome, run};
use lams::study::participant::ParticipantConfig;
use std::time::Duration;

fn bench(methods: &[Method], llm: BenchLlm, out: &std::path::Path, seed: u64) -> Vec<TrialOutcome> {
    let opts = BenchOptions {
        tasks: vec![
            Task::load("water-pouring", None).unwrap(),
            Task::load("book-storage", None).unwrap(),
        ],
        methods: methods.to_vec(),
        participants: 2,
        trials: 3,
        layouts: vec![0, 1, 2],
        out: out.to_path_buf(),
        participant: ParticipantConfig {
            noise: 0.3,
            seed,
            ..ParticipantConfig::default()
        },
        population: None,
        llm,
        config: Config::default(),
        setup: MethodSetup::default(),
        limit: Duration::from_secs(900),
    };
    let mut calls = 0;
    let summary = run(opts, |_, _| calls += 1).unwrap();
    assert_eq!(calls, summary.outcomes.len());
    // The report read every trial's log.
    assert_eq!(summary.report.trials, summary.outcomes.len());
    assert!(
        out.join("switches.svg").exists()
            && out.join("report.md").exists()
            && out.join("bench.json").exists()
    );
    summary.outcomes
}

#[test]
fn the_same_seed_gives_the_same_study_and_every_trial_completes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let methods = [
        Method::Manual,
        Method::Grouped,
        Method::Heuristic,
        Method::Lams,
    ];
    let one = bench(&methods, BenchLlm::Oracle, a.path(), 3);
    let two = bench(&methods, BenchLlm::Oracle, b.path(), 3);
    assert_eq!(one, two);
    assert_eq!(one.len(), 2 * 2 * 4 * 3);
    assert!(
        one.iter().all(|o| o.success),
        "{:?}",
        one.iter().find(|o| !o.success)
    );
    // The oracle answers every need: LAMS needs no manual switch.
    assert!(
        one.iter()
            .filter(|o| o.method == Method::Lams)
            .all(|o| o.switches == 0)
    );
}

#[test]
fn the_memory_method_needs_fewer_corrections_in_trial_3_than_in_trial_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = bench(&[Method::Memory], BenchLlm::None, dir.path(), 5);
    for task in ["water-pouring", "book-storage"] {
        let total = |trial: u32| -> u32 {
            out.iter()
                .filter(|o| o.task == task && o.trial == trial)
                .map(|o| o.switches)
                .sum()
        };
        assert!(
            total(3) < total(1),
            "{task}: trial 1 {} vs trial 3 {}",
            total(1),
            total(3)
        );
    }
}
