//! The engine without a terminal, in real time: the control loop ticks at its rate, scripted
//! events arrive at their moments, and LLM answers come back from a real server. Tests use it
//! to show the loop keeps its rate while requests are out.

use super::engine::Engine;
use crate::session::Event;
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedReceiver;

/// What a headless run saw.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub ticks: u32,
    /// The longest time between two ticks.
    pub max_tick_gap: Duration,
}

/// Runs `engine` for `duration`, feeding `script` (events at offsets from the start, in
/// order) and the LLM's answers; `probe` sees the engine after every tick.
pub async fn run(
    engine: &mut Engine,
    answers: &mut UnboundedReceiver<Event>,
    mut script: Vec<(Duration, Event)>,
    duration: Duration,
    rate_hz: f64,
    mut probe: impl FnMut(Duration, &Engine),
) -> Report {
    script.sort_by_key(|(t, _)| *t);
    let mut script = script.into_iter().peekable();
    let t0 = Instant::now();
    let period = Duration::from_secs_f64(1.0 / rate_hz.max(1.0));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut report = Report::default();
    let mut last_tick: Option<Instant> = None;
    engine.feed(Event::Tick(t0.elapsed()));
    while t0.elapsed() < duration && !engine.quit {
        tokio::select! {
            _ = tick.tick() => {
                let now = t0.elapsed();
                while let Some((_, event)) = script.next_if(|(at, _)| *at <= now) {
                    engine.feed(event);
                }
                engine.poll_arm(now);
                engine.feed(Event::Tick(now));
                if let Some(last) = last_tick {
                    report.max_tick_gap = report.max_tick_gap.max(last.elapsed());
                }
                last_tick = Some(Instant::now());
                report.ticks += 1;
                probe(now, engine);
            }
            Some(answer) = answers.recv() => engine.feed(answer),
        }
    }
    report
}
