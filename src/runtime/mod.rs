//! The live program: devices, the terminal and the event loop (tokio; the other places tokio
//! runs are a real arm's client thread and a simulation waiting on a real LLM server). It owns
//! the terminal, the input streams, the signals and the engine; passes key presses to the app (`tui::app`) and gamepad input, arm
//! state, signals and the clock to the session as events; draws the app when the screen
//! changed, and sends the same moments to the experimenter's consoles (`attach`), whose
//! commands it checks and feeds to the session. Headless, there is no terminal: only the
//! gamepad and the consoles.
//! Every way out — quit, Ctrl-C, SIGTERM, SIGHUP, an error, a panic — stops the arm first and
//! restores the terminal.

pub mod attach;
pub mod engine;
pub mod headless;
pub mod preflight;
pub mod study;

use crate::arm::ArmBackend;
use crate::arm::kortex::KortexArm;
use crate::arm::safety::Safe;
use crate::arm::sim::SimArm;
use crate::core::task::Task;
use crate::input::{InputEvent, InputOptions};
use crate::session::{Event, InputSource, StopOrigin};
use crate::store::config::{ArmKind, Config};
use crate::tui::app::App;
use crate::tui::theme::Theme;
use color_eyre::eyre::{Result, WrapErr};
use crossterm::event::{Event as TermEvent, EventStream, KeyEventKind, KeyboardEnhancementFlags};
use engine::{Engine, EngineOptions};
use futures_util::StreamExt;
use std::time::{Duration, Instant};
use tokio::signal::unix::{SignalKind, signal};

/// Frames are drawn (and sent to consoles) at most this often (SSH links are slow).
const FRAME: Duration = Duration::from_millis(33);

/// What `lams run` was asked to do: the trial, and how the terminal and the screens run it.
pub struct RunOptions {
    pub config: Config,
    pub trial: engine::Trial,
    pub theme: Theme,
    /// Shown on the status line once the screen is up.
    pub notices: Vec<String>,
    /// Wait for the experimenter (t) before the trial starts.
    pub wait_start: bool,
    /// Start with the participant's blind view (`b` toggles it).
    pub blind: bool,
    /// Return as soon as the trial ends (a study's trial), instead of at quit.
    pub end_with_trial: bool,
    /// No terminal: the participant's input is the gamepad, and the consoles are the screens.
    pub headless: bool,
    /// Where the study stands, for the experimenter's screens (in a study).
    pub study: Option<String>,
    /// The input devices' mappings and what was chosen (`--input`, `--input-device`).
    pub inputs: InputOptions,
    /// Unattended: the trial ends by itself once its task has been complete this long (as the
    /// experimenter would end it), with `end_with_trial`.
    pub end_after_task: Option<Duration>,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The trial ended (the experimenter ended it); with `end_with_trial` only.
    TrialEnded,
    /// Quit: q, Ctrl-C, a signal, or the terminal went away.
    Quit,
}

/// The configured arm under the safety layer: the Kortex arm, a ROS arm through rosbridge, or
/// a simulated Gen3 standing at `task`'s start. It is reached before the screen is taken, so a wrong address or password is
/// said plainly.
pub fn connect_arm(config: &Config, task: &Task) -> Result<Safe<Box<dyn ArmBackend>>> {
    let backend: Box<dyn ArmBackend> = match config.arm {
        ArmKind::Kortex => {
            let mut k = config.kortex.clone();
            k.apply_env();
            eprintln!("lams: connecting to the arm at {}…", k.address());
            let wait = k.startup_wait();
            Box::new(KortexArm::connect(k, wait)?)
        }
        ArmKind::Ros => {
            eprintln!("lams: connecting to rosbridge at {}…", config.ros.url);
            // `--arm ros` may come after the config's own check.
            config
                .ros
                .validate()?
                .check_watchdog(config.safety.watchdog_ms)?;
            let names: Vec<&str> = task.objects.iter().map(|o| o.name.as_str()).collect();
            config.ros.check_objects(&task.name, &names)?;
            Box::new(crate::arm::ros::RosArm::connect(
                config.ros.clone(),
                config.ros.startup_wait(),
            )?)
        }
        ArmKind::Sim => Box::new(SimArm::new(config.sim, task.start, task.start_gripper)),
    };
    Ok(Safe::new(backend, config.safety)?)
}

/// Runs the trial on this terminal (or headless), with the consoles of `attach`, if any.
pub fn run(opts: RunOptions, attach: Option<&mut attach::Server>) -> Result<Ending> {
    let arm = connect_arm(&opts.config, &opts.trial.setup.task)?;
    current_thread()?.block_on(run_async(opts, Box::new(arm), attach))
}

/// The runtime each of lams' own event loops runs on — the trial's, a console's, the console
/// server's thread, `lams predict`'s call: one thread, with timers and sockets. (Below this
/// room, a real arm's client thread and a simulation waiting on a real LLM server build the
/// same kind of runtime for themselves: see docs/ARCHITECTURE.md, "Where tokio runs".)
pub fn current_thread() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
}

/// Restores the terminal when dropped, also during a panic's unwinding.
struct TerminalGuard {
    enhanced: bool,
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore_terminal(self.enhanced);
    }
}

fn restore_terminal(enhanced: bool) {
    if enhanced {
        let _ = crossterm::execute!(
            std::io::stdout(),
            crossterm::event::PopKeyboardEnhancementFlags
        );
    }
    // Not `ratatui::restore`, which prints its failure with `eprintln!`: with the terminal gone
    // (stderr with it) that panics, and a panic while unwinding aborts, leaving the consoles'
    // socket behind.
    if let Err(e) = ratatui::try_restore() {
        tracing::debug!("the terminal could not be restored: {e}");
    }
}

/// The participant's terminal: the screen and its key stream.
struct Terminal {
    screen: ratatui::DefaultTerminal,
    events: EventStream,
    _guard: TerminalGuard,
}

impl Terminal {
    /// Takes the terminal, with key release events where it reports them; restores it when
    /// dropped and on a panic.
    fn take() -> Result<Terminal> {
        let screen = ratatui::try_init().wrap_err("cannot set up the terminal")?;
        let enhanced = matches!(
            crossterm::terminal::supports_keyboard_enhancement(),
            Ok(true)
        ) && crossterm::execute!(
            std::io::stdout(),
            crossterm::event::PushKeyboardEnhancementFlags(
                KeyboardEnhancementFlags::REPORT_EVENT_TYPES
            )
        )
        .is_ok();
        let previous_hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore_terminal(enhanced);
            previous_hook(info);
        }));
        tracing::info!("terminal ready; key release events: {enhanced}");
        Ok(Terminal {
            screen,
            events: EventStream::new(),
            _guard: TerminalGuard { enhanced },
        })
    }
}

/// The next terminal event; never, headless.
async fn next_term_event(terminal: &mut Option<Terminal>) -> Option<std::io::Result<TermEvent>> {
    match terminal {
        Some(t) => t.events.next().await,
        None => std::future::pending().await,
    }
}

/// The signals that end a run: SIGTERM, SIGHUP (the terminal went away) and SIGINT.
struct Signals {
    term: tokio::signal::unix::Signal,
    hup: tokio::signal::unix::Signal,
    int: tokio::signal::unix::Signal,
}

impl Signals {
    fn listen() -> std::io::Result<Signals> {
        Ok(Signals {
            term: signal(SignalKind::terminate())?,
            hup: signal(SignalKind::hangup())?,
            int: signal(SignalKind::interrupt())?,
        })
    }

    /// The next of them, said in the log.
    async fn next(&mut self) {
        tokio::select! {
            _ = self.term.recv() => tracing::info!("SIGTERM"),
            _ = self.hup.recv() => tracing::info!("SIGHUP: the terminal went away"),
            _ = self.int.recv() => tracing::info!("SIGINT"),
        }
    }
}

/// The session's first events: the clock, the keyboard as an input (with a terminal), the start
/// (unless the experimenter starts it), the notices, and what the experimenter is waited for.
fn begin(
    engine: &mut Engine,
    now: Duration,
    keyboard: bool,
    wait_start: bool,
    notices: Vec<String>,
) {
    engine.feed(Event::Tick(now));
    if keyboard {
        engine.feed(Event::InputConnected(
            InputSource::Keyboard,
            "keyboard".into(),
        ));
    }
    if !wait_start {
        engine.feed(Event::Start);
    }
    for n in notices {
        engine.feed(Event::Notice(n));
    }
    // After the notices, so that it is the line the experimenter reads.
    if wait_start {
        engine.feed(Event::Notice("Waiting: press t to start the trial".into()));
    }
}

/// A key press or another terminal event, for the participant's app and the session. A terminal
/// that fails or is gone quits.
fn on_terminal(
    engine: &mut Engine,
    screens: &mut attach::Screens<'_>,
    ev: Option<std::io::Result<TermEvent>>,
    now: Duration,
) {
    match ev {
        Some(Ok(TermEvent::Key(key))) => {
            let (app, facts) = screens.participant(&engine.session);
            let reaction = app.key(key, now, &facts);
            for event in reaction.events {
                engine.feed(event);
            }
            engine.io.dirty |= reaction.redraw;
        }
        Some(Ok(TermEvent::Resize(..))) => engine.io.dirty = true,
        Some(Ok(TermEvent::FocusLost)) => screens.participant.focus_lost(),
        Some(Ok(_)) => {}
        Some(Err(e)) => {
            tracing::error!("terminal input failed: {e}");
            engine.feed(Event::Quit);
        }
        None => engine.feed(Event::Quit),
    }
}

/// One control period: the arm's reading, the keyboard's stick (with a terminal), the tick.
fn on_tick(engine: &mut Engine, screens: &mut attach::Screens<'_>, keyboard: bool, t: Duration) {
    engine.poll_arm(t);
    if keyboard {
        // Its stick, and with scanning or a one-axis device its switches and axis.
        for event in screens.participant.input(t) {
            engine.feed(event);
        }
    }
    engine.feed(Event::Tick(t));
}

/// The trial's event loop: the session, its screens and inputs, until quit (or, in a study,
/// the trial's end).
async fn run_async(
    opts: RunOptions,
    arm: Box<dyn ArmBackend>,
    server: Option<&mut attach::Server>,
) -> Result<Ending> {
    let t0 = Instant::now();
    let now = move || t0.elapsed();
    let config = opts.config;
    let log_name = opts
        .trial
        .session_log
        .as_ref()
        .map(|l| l.path().display().to_string());
    let (mut engine, mut answers_rx) = Engine::new(EngineOptions {
        trial: opts.trial,
        arm,
    })
    .wrap_err("cannot start the session")?;
    let mut screens = attach::Screens {
        participant: App::new(&config.keyboard).with_blind(opts.blind),
        log: log_name,
        study: opts.study,
        server,
    };
    let mut signals = Signals::listen()?;
    let mut terminal = if opts.headless {
        None
    } else {
        Some(Terminal::take()?)
    };
    let keyboard = terminal.is_some();
    let mut input_rx = crate::input::spawn(&opts.inputs);
    let mut input_open = true;
    begin(&mut engine, now(), keyboard, opts.wait_start, opts.notices);

    let period = Duration::from_secs_f64(1.0 / config.control.rate_hz);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_draw: Option<Instant> = None;

    let trial_over = |e: &Engine| opts.end_with_trial && e.session.ended();
    // The scripted participant's view of this trial, redrawn every control period.
    static TRIAL_RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let trial_run = TRIAL_RUNS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let mut complete_since: Option<Duration> = None;
    while !(engine.io.quit || trial_over(&engine)) {
        tokio::select! {
            _ = tick.tick() => {
                on_tick(&mut engine, &mut screens, keyboard, now());
                if let Some(scripted) = &opts.inputs.scripted {
                    scripted.sight.trial(trial_run, &engine.session);
                }
                if let Some(after) = opts.end_after_task.filter(|_| opts.end_with_trial) {
                    complete_since = engine.session.success().then(|| complete_since.unwrap_or(now()));
                    if complete_since.is_some_and(|t| now().saturating_sub(t) >= after)
                        && !engine.session.ended()
                    {
                        tracing::info!("the task is complete: the trial ends by itself");
                        engine.feed(Event::Experimenter(crate::session::Command::EndTrial));
                    }
                }
                if engine.io.dirty && last_draw.is_none_or(|d| d.elapsed() >= FRAME) {
                    draw(&mut terminal, &mut screens, &engine, &opts.theme)?;
                    engine.io.dirty = false;
                    last_draw = Some(Instant::now());
                }
            }
            message = screens.next() => screens.take(&mut engine, message),
            ev = next_term_event(&mut terminal) => on_terminal(&mut engine, &mut screens, ev, now()),
            Some(answer) = answers_rx.recv() => engine.feed(answer),
            input = input_rx.recv(), if input_open => match input {
                Some(ev) => feed_input(&mut engine, &mut screens, ev, now()),
                None => input_open = false,
            },
            _ = signals.next() => engine.feed(Event::Quit),
        }
    }
    // The consoles see how the trial ended.
    screens.publish(&engine.session);
    if let Some(scripted) = &opts.inputs.scripted {
        scripted.sight.idle();
    }
    if engine.io.quit {
        tracing::info!("quit");
        Ok(Ending::Quit)
    } else {
        tracing::info!("the trial ended");
        Ok(Ending::TrialEnded)
    }
}

/// One frame: the participant's terminal (if any) and the consoles.
fn draw(
    terminal: &mut Option<Terminal>,
    screens: &mut attach::Screens<'_>,
    engine: &Engine,
    theme: &Theme,
) -> Result<()> {
    if let Some(t) = terminal.as_mut() {
        let (app, facts) = screens.participant(&engine.session);
        t.screen.draw(|f| app.draw(&facts, theme, f))?;
    }
    screens.publish(&engine.session);
    Ok(())
}

/// An input device's event: to the session, or (a screen command) to the participant's app as
/// the key it stands for, a stop it releases being the device's own.
fn feed_input(
    engine: &mut Engine,
    screens: &mut attach::Screens<'_>,
    ev: InputEvent,
    now: Duration,
) {
    match ev {
        InputEvent::Ui(source, ui) => {
            let (app, facts) = screens.participant(&engine.session);
            let Some(key) = crate::input::ui_key_for_app(ui, app.help()) else {
                return;
            };
            let reaction = app.key(key, now, &facts);
            for event in reaction.events {
                engine.feed(match event {
                    Event::ReleaseStop(StopOrigin::Terminal) => {
                        Event::ReleaseStop(crate::input::origin(source))
                    }
                    e => e,
                });
            }
            engine.io.dirty |= reaction.redraw;
        }
        InputEvent::Notice(n) => engine.feed(Event::Notice(n)),
        InputEvent::Unavailable(why) => tracing::warn!("no input source: {why}"),
        ev => {
            if let Some(event) = ev.session_event() {
                engine.feed(event);
            }
        }
    }
}

/// Shows the set-up form until the experimenter starts (the chosen form) or cancels (`None`).
pub fn choose(
    mut form: crate::tui::setup_form::SetupForm,
    theme: &Theme,
) -> Result<Option<crate::tui::setup_form::SetupForm>> {
    use crate::tui::setup_form::FormOutcome;
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = TerminalGuard { enhanced: false };
    loop {
        terminal.draw(|f| form.render(theme, f))?;
        if let TermEvent::Key(key) = crossterm::event::read()?
            && key.kind == KeyEventKind::Press
        {
            match form.key(key) {
                FormOutcome::Start => return Ok(Some(form)),
                FormOutcome::Cancel => return Ok(None),
                FormOutcome::Nothing => {}
            }
        }
    }
}
