//! Code the integration tests share.

#![allow(dead_code)]

pub mod fake_kortex;
pub mod fake_rosbridge;

/// Bytes from hex digits, whitespace ignored: how the wire-format tests write their vectors.
pub fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// When the arm last stopped because the stick went neutral, from a session's log.
pub fn last_neutral_stop(logs: &[lams::session::LogRecord]) -> std::time::Duration {
    logs.iter()
        .rev()
        .find_map(|r| match r {
            lams::session::LogRecord::Stop {
                at_ms,
                reason: lams::session::StopReason::Neutral,
            } => Some(std::time::Duration::from_millis(*at_ms)),
            _ => None,
        })
        .expect("a stop")
}

/// `method` on water pouring, layout 0, trial 1, on the simulated arm, its LLM answered by
/// `responder`; not started yet.
pub fn water_pouring(
    config: &lams::store::config::Config,
    method: lams::session::methods::Method,
    responder: Box<dyn lams::sim::lockstep::Responder>,
) -> lams::sim::lockstep::Lockstep {
    use lams::session::methods::{self, MethodSetup};
    let task = lams::core::task::Task::load("water-pouring", None).unwrap();
    let switcher = methods::method(
        method,
        &MethodSetup {
            subtasks: task.subtasks.clone(),
            ..MethodSetup::default()
        },
    )
    .unwrap();
    let setup = lams::session::Setup {
        trial: Some(1),
        ..lams::session::Setup::new(task, 0, config)
    };
    lams::sim::lockstep::Lockstep::simulated(setup, switcher, config)
        .unwrap()
        .with_responder(responder)
}
