//! The engine without a terminal, in real time: the control loop ticks at its rate, scripted
//! events arrive at their moments, and LLM answers come back from a real server. Tests use it
//! to show the loop keeps its rate while requests are out, and ([`run_with_screens`]) to run a
//! session with experimenter consoles attached over a real socket.

use super::FRAME;
use super::attach::Screens;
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
    script: Vec<(Duration, Event)>,
    duration: Duration,
    rate_hz: f64,
    mut probe: impl FnMut(Duration, &Engine),
) -> Report {
    let mut screens = Screens {
        participant: crate::tui::app::App::new(&Default::default()),
        log: None,
        study: None,
        server: None,
    };
    let probe = move |now: Duration, engine: &Engine, _: &Screens<'_>| probe(now, engine);
    run_with_screens(
        engine,
        answers,
        &mut screens,
        script,
        duration,
        rate_hz,
        probe,
    )
    .await
}

/// [`run`] with both screens: the consoles of `screens.server` are sent the session at the
/// frame rate as the terminal would draw it, and their commands are taken as the terminal's
/// loop takes them; `probe` also sees the screens (the participant's app).
pub async fn run_with_screens(
    engine: &mut Engine,
    answers: &mut UnboundedReceiver<Event>,
    screens: &mut Screens<'_>,
    mut script: Vec<(Duration, Event)>,
    duration: Duration,
    rate_hz: f64,
    mut probe: impl FnMut(Duration, &Engine, &Screens<'_>),
) -> Report {
    script.sort_by_key(|(t, _)| *t);
    let mut script = script.into_iter().peekable();
    let t0 = Instant::now();
    let period = Duration::from_secs_f64(1.0 / rate_hz.max(1.0));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut report = Report::default();
    let mut last_tick: Option<Instant> = None;
    let mut last_frame: Option<Instant> = None;
    engine.feed(Event::Tick(t0.elapsed()));
    while t0.elapsed() < duration && !engine.io.quit {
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
                if screens.server.is_some()
                    && engine.io.dirty
                    && last_frame.is_none_or(|f| f.elapsed() >= FRAME)
                {
                    screens.publish(&engine.session);
                    engine.io.dirty = false;
                    last_frame = Some(Instant::now());
                }
                probe(now, engine, screens);
            }
            Some(answer) = answers.recv() => engine.feed(answer),
            message = screens.next() => screens.take(engine, message),
        }
    }
    report
}
