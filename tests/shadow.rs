//! `lams shadow`: a logged trial replayed through other methods gives the counts worked out by
//! hand, and each method learns from the corrections it would have needed.

use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::{Action, Direction, Mode};
use lams::session::LlmFailure;
use lams::session::methods::{Method, MethodSetup};
use lams::sim::lockstep::Responder;
use lams::sim::shadow::{Replay, ShadowTrial};
use std::sync::LazyLock;
use std::time::Duration;

static SETUP: LazyLock<MethodSetup> = LazyLock::new(MethodSetup::default);

/// A replay of logs through `methods`, using the logs' live records where they have them.
fn replay(methods: &[Method]) -> Replay<'_> {
    Replay {
        methods,
        setup: &SETUP,
        config_dir: None,
        offline_only: false,
    }
}

/// Each method's count, and whether it came from live records.
fn counts(t: &ShadowTrial) -> Vec<(Method, u32, bool)> {
    t.estimates
        .iter()
        .map(|e| (e.method, e.corrections, e.live))
        .collect()
}

/// Always predicts "Up: Pitch up" and counts rule-writer calls.
struct PitchUp {
    rules: usize,
}

impl Responder for PitchUp {
    fn predict(&mut self, _p: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let mut m = Mode::TRANSLATE;
        m.set(Direction::Up, Some(Action::PitchUp));
        let mut p = Prediction::certain(&m);
        for i in 1..4 {
            p.distributions[i] = None;
        }
        (Duration::ZERO, Ok(p))
    }
    fn write_rules(&mut self, _p: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        self.rules += 1;
        (Duration::ZERO, Ok("1. Move up above the cap.".into()))
    }
}

const LOG: &str = r#"{"event":"log-start","schema":1,"participant":"P01","task":"water-pouring","layout":0,"trial":1,"method":"manual","started":"2026-12-13T06:00:00Z","lams_version":"0.1.0"}
{"event":"trial-start","at_ms":0,"task":"water-pouring","layout":0,"trial":1,"method":"manual","mode":["move-forward","move-backward","move-left","move-right"]}
{"event":"trigger","at_ms":0,"trigger":{"kind":"task-start"}}
{"event":"state","at_ms":0,"pose":[30.0,10.0,30.0,180.0,0.0,90.0],"gripper":0.0,"objects":[]}
{"event":"stick","at_ms":100,"x":0.0,"y":1.0}
{"event":"stop","at_ms":900,"reason":"neutral"}
{"event":"mode-change","at_ms":1200,"directions":["up"],"mode":["move-up","move-backward","move-left","move-right"],"initiator":"manual"}
{"event":"manual-switches","at_ms":1500,"directions":["up"],"added":1,"total":1}
{"event":"stick","at_ms":1500,"x":0.0,"y":0.8}
{"event":"stop","at_ms":2500,"reason":"neutral"}
{"event":"trigger","at_ms":4000,"trigger":{"kind":"pause"}}
{"event":"state","at_ms":4000,"pose":[30.0,10.0,38.0,180.0,0.0,90.0],"gripper":0.0,"objects":[]}
{"event":"stick","at_ms":4500,"x":0.1,"y":-1.0}
{"event":"trial-end","at_ms":6000,"switches":1,"success":false,"reason":"quit"}
"#;

#[test]
fn a_logged_trial_replays_to_the_counts_worked_out_by_hand() {
    let mut oracle = PitchUp { rules: 0 };
    let methods = [Method::Manual, Method::Lams, Method::StaticLlm];
    let mut carried = lams::sim::shadow::Carried::new();
    let t = replay(&methods)
        .trial(
            std::path::Path::new("t.jsonl"),
            LOG,
            &mut oracle,
            &mut carried,
        )
        .unwrap();
    assert_eq!(t.real, 1);
    assert_eq!(t.method, "manual");
    // Manual: the one change the user made, at the push that used it.
    // LAMS: Pitch up at the start (the user moved forward: 1), Move forward after the
    // correction while the user moved up (2); then Pitch up again, Down untouched.
    assert_eq!(
        counts(&t),
        vec![
            (Method::Manual, 1, false),
            (Method::Lams, 2, false),
            (Method::StaticLlm, 2, false)
        ]
    );
    // LAMS learned from its corrections; static-llm does not write rules.
    assert_eq!(oracle.rules, 2);
    // And carries what it learned into the participant's next trial.
    let key = (
        "P01".to_string(),
        "water-pouring".to_string(),
        "manual".to_string(),
        Method::Lams,
    );
    assert_eq!(
        carried[&key].rules,
        vec!["Move up above the cap.".to_string()]
    );
    assert_eq!(carried[&key].examples.len(), 2);
}

#[test]
fn a_file_that_is_not_a_log_is_refused() {
    let mut oracle = PitchUp { rules: 0 };
    let mut carried = lams::sim::shadow::Carried::new();
    let e = replay(&[Method::Manual])
        .trial(
            std::path::Path::new("x.jsonl"),
            "{\"event\":\"notice\"}\n",
            &mut oracle,
            &mut carried,
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a session log"), "{e}");
}
