//! The simulated participant completes both study tasks on every layout, with Manual,
//! Grouped Mapping and the heuristic; and with an oracle LLM that always answers the mode it
//! needs, it needs no correction at all — so the plan and the switch counting agree.

use lams::core::Action;
use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::task::Task;
use lams::session::methods::{self, Method, MethodSetup};
use lams::session::{LlmFailure, Setup};
use lams::store::config::Config;
use lams::study::lockstep::{Lockstep, Responder};
use lams::study::participant::{Participant, ParticipantConfig};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Answers every mode request with the action the participant needs, in its direction.
struct Oracle {
    wanted: Arc<Mutex<Option<Action>>>,
}

impl Responder for Oracle {
    fn predict(&mut self, _prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let mut p = Prediction::default();
        if let Some(a) = *self.wanted.lock().unwrap() {
            p.set_certain(a);
        }
        (Duration::from_millis(300), Ok(p))
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        (
            Duration::from_millis(300),
            Ok("1. Do as the user does.".into()),
        )
    }
}

/// Runs one trial; returns (success, manual switches, virtual seconds).
fn trial(task_name: &str, layout: usize, method: Method) -> (bool, u32, f64) {
    trial_with(task_name, layout, method, ParticipantConfig::default())
}

fn trial_with(
    task_name: &str,
    layout: usize,
    method: Method,
    cfg: ParticipantConfig,
) -> (bool, u32, f64) {
    let config = Config::default();
    let task = Task::load(task_name, None).unwrap();
    let plan = task.plan.clone();
    let setup = MethodSetup {
        subtasks: task.subtasks.clone(),
        ..MethodSetup::default()
    };
    let wanted = Arc::new(Mutex::new(None));
    let mut rig = Lockstep::simulated(
        Setup::new(task, layout, &config),
        methods::method(method, &setup).unwrap(),
        &config,
    )
    .unwrap()
    .with_responder(Box::new(Oracle {
        wanted: wanted.clone(),
    }));
    let mut p = Participant::new(plan, method, cfg);
    lams::study::bench::drive(&mut rig, &mut p, &wanted, Duration::from_secs(600));
    (
        rig.session.success(),
        rig.session.switches(),
        rig.now().as_secs_f64(),
    )
}

#[test]
fn the_participant_completes_both_tasks_on_every_layout_with_the_baselines() {
    for task in ["water-pouring", "book-storage"] {
        for layout in 0..4 {
            for method in [Method::Manual, Method::Grouped, Method::Heuristic] {
                let (ok, switches, secs) = trial(task, layout, method);
                assert!(
                    ok,
                    "{task} layout {layout} with {method}: not done after {secs:.0} s"
                );
                assert!(
                    switches > 0,
                    "{task} {layout} {method}: a baseline needs switches"
                );
            }
        }
    }
}

#[test]
fn with_an_oracle_llm_no_correction_is_needed() {
    for task in ["water-pouring", "book-storage"] {
        for layout in 0..4 {
            let (ok, switches, secs) = trial(task, layout, Method::Lams);
            assert!(ok, "{task} layout {layout}: not done after {secs:.0} s");
            assert_eq!(
                switches, 0,
                "{task} layout {layout}: the oracle answered every need"
            );
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_trial() {
    let noisy = |seed| ParticipantConfig {
        noise: 0.4,
        seed,
        ..ParticipantConfig::default()
    };
    let a = trial_with("book-storage", 2, Method::Manual, noisy(7));
    let b = trial_with("book-storage", 2, Method::Manual, noisy(7));
    assert_eq!(a, b);
    assert!(a.0, "a noisy participant still finishes");
}

#[test]
fn a_plan_naming_an_unknown_object_is_a_clear_error() {
    let base = std::fs::read_to_string(format!(
        "{}/tasks/book-storage.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let text = base.replacen(
        "goal = \"reach\"\nobject = \"book shelf\"",
        "goal = \"reach\"\nobject = \"shelf\"",
        1,
    );
    assert_ne!(text, base);
    let e = Task::parse(&text, "b.toml").unwrap_err().to_string();
    assert!(
        e.starts_with("b.toml:") && e.contains("\"shelf\", which is not a declared object"),
        "{e}"
    );
}
