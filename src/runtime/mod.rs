//! The only place with tokio tasks and devices: turns key presses, gamepad input, arm state,
//! signals and the clock into session events, performs the session's effects, and draws.
//! Every way out — quit, Ctrl-C, SIGTERM, SIGHUP, an error, a panic — stops the arm first and
//! restores the terminal.

#[cfg(feature = "gamepad")]
pub mod gamepad;
pub mod keyboard;

use crate::arm::StopOnDrop;
use crate::arm::sim::SimArm;
use crate::config::Config;
use crate::core::learning::Learning;
use crate::llm::LlmClient;
use crate::llm::predict::{predict, write_rules};
use crate::prompt::Prompt;
use crate::session::switcher::MethodSetup;
use crate::session::{Effect, Event, InputSource, RequestId, Session, Setup};
use crate::store::learning;
use crate::store::task::Task;
use crate::tui::theme::Theme;
use crate::tui::{self};
use color_eyre::eyre::{Result, WrapErr};
use crossterm::event::{Event as TermEvent, EventStream, KeyEventKind, KeyboardEnhancementFlags};
use futures_util::StreamExt;
use keyboard::{KeyCommand, KeyStick, command_for};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc::UnboundedSender;

/// Frames are drawn at most this often (SSH links are slow).
const FRAME: Duration = Duration::from_millis(33);

/// What `lams run` was asked to do.
pub struct RunOptions {
    pub config: Config,
    pub config_dir: Option<PathBuf>,
    pub task: Task,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: String,
    pub theme: Theme,
    /// What the method starts from (prompts, settings, what was learned before).
    pub method_setup: MethodSetup,
    /// The LLM, or why there is none (lams then runs offline: LLM methods keep their mode).
    pub llm: std::result::Result<LlmClient, String>,
    /// Where the method's learning is saved (per participant and task).
    pub learning_path: Option<PathBuf>,
    /// Shown on the status line once the screen is up.
    pub notices: Vec<String>,
}

/// The LLM calls in flight: each runs as its own task and answers through the channel, so the
/// control loop never waits on one.
struct LlmLink {
    client: std::result::Result<LlmClient, String>,
    calls: HashMap<RequestId, tokio::task::AbortHandle>,
    answers: UnboundedSender<Event>,
}

impl LlmLink {
    fn start(
        &mut self,
        id: RequestId,
        call: impl std::future::Future<Output = Event> + Send + 'static,
    ) {
        let answers = self.answers.clone();
        let handle = tokio::spawn(async move {
            let _ = answers.send(call.await);
        });
        self.calls.retain(|_, h| !h.is_finished());
        self.calls.insert(id, handle.abort_handle());
    }

    fn predict(&mut self, id: RequestId, prompt: Prompt) {
        match self.client.clone() {
            Ok(client) => self.start(id, async move {
                let result = predict(&client, &prompt).await.map_err(|e| e.to_string());
                Event::Predicted { id, result }
            }),
            Err(why) => {
                let _ = self.answers.send(Event::Predicted {
                    id,
                    result: Err(why),
                });
            }
        }
    }

    fn write_rules(&mut self, id: RequestId, prompt: Prompt) {
        match self.client.clone() {
            Ok(client) => self.start(id, async move {
                let result = write_rules(&client, &prompt)
                    .await
                    .map_err(|e| e.to_string());
                Event::RulesWritten { id, result }
            }),
            Err(why) => {
                let _ = self.answers.send(Event::RulesWritten {
                    id,
                    result: Err(why),
                });
            }
        }
    }

    fn cancel(&mut self, id: RequestId) {
        if let Some(h) = self.calls.remove(&id) {
            h.abort();
        }
    }
}

/// Saves learning files on a thread of their own, in order, so a slow disk never stalls the
/// control loop.
fn spawn_saver(path: PathBuf, task: String) -> std::sync::mpsc::Sender<Learning> {
    let (tx, rx) = std::sync::mpsc::channel::<Learning>();
    let spawned = std::thread::Builder::new()
        .name("lams-save".into())
        .spawn(move || {
            while let Ok(mut learning) = rx.recv() {
                // Only the newest of a burst matters.
                while let Ok(newer) = rx.try_recv() {
                    learning = newer;
                }
                match learning::save(&path, &task, &learning) {
                    Ok(()) => tracing::info!(
                        "saved {} rules, {} examples to {}",
                        learning.rules.len(),
                        learning.examples.len(),
                        path.display()
                    ),
                    Err(e) => tracing::error!("{e}"),
                }
            }
        });
    if let Err(e) = spawned {
        tracing::error!("no saver thread, learning will not be saved: {e}");
    }
    tx
}

pub fn run(opts: RunOptions) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(run_async(opts))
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
    ratatui::restore();
}

struct App {
    session: Session,
    arm: StopOnDrop,
    llm: LlmLink,
    saver: Option<std::sync::mpsc::Sender<Learning>>,
    help: bool,
    dirty: bool,
    quit: bool,
}

impl App {
    fn feed(&mut self, event: Event) {
        let effects = self.session.handle(event);
        self.perform(effects, true);
    }

    fn perform(&mut self, effects: Vec<Effect>, report_failures: bool) {
        for effect in effects {
            match effect {
                Effect::Arm(command) => {
                    if let Err(e) = self.arm.send(&command) {
                        tracing::warn!("arm command {command:?} failed: {e}");
                        if report_failures {
                            let follow = self.session.handle(crate::lockstep::arm_error_event(e));
                            self.perform(follow, false);
                        }
                    }
                }
                Effect::Log(record) => match serde_json::to_string(&record) {
                    Ok(line) => tracing::info!(target: "lams::record", "{line}"),
                    Err(e) => tracing::warn!("could not serialise a log record: {e}"),
                },
                Effect::Predict { id, prompt } => self.llm.predict(id, prompt),
                Effect::WriteRules { id, prompt } => self.llm.write_rules(id, prompt),
                Effect::Cancel(id) => self.llm.cancel(id),
                Effect::SaveLearning(learning) => match &self.saver {
                    Some(tx) => {
                        if tx.send(learning).is_err() {
                            tracing::error!("the saver thread is gone; learning not saved");
                        }
                    }
                    None => tracing::info!("learning not saved: no data folder"),
                },
                Effect::Redraw => self.dirty = true,
                Effect::Quit => self.quit = true,
            }
        }
    }
}

async fn run_async(opts: RunOptions) -> Result<()> {
    let t0 = Instant::now();
    let now = move || t0.elapsed();
    let config = opts.config;
    let sim = SimArm::new(config.sim, opts.task.start, opts.task.start_gripper).starting_at(now());
    let arm = StopOnDrop(Box::new(sim));
    let setup = Setup {
        task: opts.task,
        layout: opts.layout,
        trial: opts.trial,
        arm: arm.name().to_string(),
        control: config.control,
        stick: config.stick,
        speeds: config.speeds,
        predictor: match &opts.llm {
            Ok(c) => describe(c),
            Err(why) => format!("offline: {why}"),
        },
    };
    let switcher = crate::session::switcher::method(&opts.method, &opts.method_setup)
        .map_err(color_eyre::eyre::Report::msg)?;
    let task_name = setup.task.name.clone();
    let session = Session::new(setup, switcher).wrap_err("cannot start the session")?;
    let (answers, mut answers_rx) = tokio::sync::mpsc::unbounded_channel();
    let saver = opts.learning_path.map(|p| spawn_saver(p, task_name));
    let mut app = App {
        session,
        arm,
        llm: LlmLink {
            client: opts.llm,
            calls: HashMap::new(),
            answers,
        },
        saver,
        help: false,
        dirty: true,
        quit: false,
    };

    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sighup = signal(SignalKind::hangup())?;
    let mut sigint = signal(SignalKind::interrupt())?;

    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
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
    let _guard = TerminalGuard { enhanced };
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore_terminal(enhanced);
        previous_hook(info);
    }));
    tracing::info!("terminal ready; key release events: {enhanced}");

    let mut keys = KeyStick::new(&config.keyboard);
    let mut events = EventStream::new();
    #[cfg_attr(not(feature = "gamepad"), allow(unused_mut))]
    let (pad_tx, mut pad_rx) = tokio::sync::mpsc::unbounded_channel();
    #[cfg(feature = "gamepad")]
    if let Err(e) = gamepad::spawn(pad_tx) {
        tracing::warn!("no gamepad thread: {e}");
    }
    #[cfg(not(feature = "gamepad"))]
    drop(pad_tx);
    let mut pad_open = cfg!(feature = "gamepad");

    app.feed(Event::Tick(now()));
    app.feed(Event::InputConnected(
        InputSource::Keyboard,
        "keyboard".into(),
    ));
    app.feed(Event::Start);
    for n in opts.notices {
        app.feed(Event::Notice(n));
    }

    let period = Duration::from_secs_f64(1.0 / config.control.rate_hz);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_draw: Option<Instant> = None;

    while !app.quit {
        tokio::select! {
            _ = tick.tick() => {
                let t = now();
                match app.arm.poll(t) {
                    Ok(state) => app.feed(Event::Arm(state)),
                    Err(e) => app.feed(crate::lockstep::arm_error_event(e)),
                }
                let stick = keys.stick(t);
                app.feed(Event::Stick(InputSource::Keyboard, stick));
                app.feed(Event::Tick(t));
                if app.dirty && last_draw.is_none_or(|d| d.elapsed() >= FRAME) {
                    let mut view = app.session.view();
                    view.help = app.help;
                    terminal.draw(|f| tui::render(&view, &opts.theme, f))?;
                    app.dirty = false;
                    last_draw = Some(Instant::now());
                }
            }
            ev = events.next() => match ev {
                Some(Ok(TermEvent::Key(key))) => {
                    let Some(command) = command_for(&key) else { continue };
                    let t = now();
                    match command {
                        KeyCommand::Push(d) => {
                            if !app.help {
                                keys.key(d, key.kind, t);
                            }
                        }
                        _ if key.kind != KeyEventKind::Press => {}
                        KeyCommand::DPad(d) => app.feed(Event::DPad(d)),
                        KeyCommand::CycleGroup => app.feed(Event::CycleGroup),
                        KeyCommand::EStop => {
                            keys.release_all();
                            app.feed(Event::EStop);
                        }
                        KeyCommand::ReleaseStop => app.feed(Event::ReleaseStop),
                        KeyCommand::ToggleHelp => {
                            app.help = !app.help;
                            keys.release_all();
                            app.dirty = true;
                        }
                        KeyCommand::CloseHelp => {
                            app.help = false;
                            app.dirty = true;
                        }
                        KeyCommand::Quit => {
                            if app.help && key.code != crossterm::event::KeyCode::Char('c') {
                                app.help = false;
                                app.dirty = true;
                            } else {
                                app.feed(Event::Quit);
                            }
                        }
                    }
                }
                Some(Ok(TermEvent::Resize(..))) => app.dirty = true,
                Some(Ok(TermEvent::FocusLost)) => keys.release_all(),
                Some(Ok(_)) => {}
                Some(Err(e)) => {
                    tracing::error!("terminal input failed: {e}");
                    app.feed(Event::Quit);
                }
                None => app.feed(Event::Quit),
            },
            Some(answer) = answers_rx.recv() => app.feed(answer),
            pad = pad_rx.recv(), if pad_open => match pad {
                Some(ev) => feed_pad(&mut app, ev),
                None => pad_open = false,
            },
            _ = sigterm.recv() => { tracing::info!("SIGTERM"); app.feed(Event::Quit) }
            _ = sighup.recv() => { tracing::info!("SIGHUP: the terminal went away"); app.feed(Event::Quit) }
            _ = sigint.recv() => { tracing::info!("SIGINT"); app.feed(Event::Quit) }
        }
    }
    tracing::info!("quit");
    Ok(())
}

#[cfg(feature = "gamepad")]
fn feed_pad(app: &mut App, ev: gamepad::PadEvent) {
    use gamepad::PadEvent;
    match ev {
        PadEvent::Connected(name) => app.feed(Event::InputConnected(InputSource::Gamepad, name)),
        PadEvent::Disconnected(name) => app.feed(Event::InputLost(InputSource::Gamepad, name)),
        PadEvent::Stick(s) => app.feed(Event::Stick(InputSource::Gamepad, s)),
        PadEvent::DPad(d) => app.feed(Event::DPad(d)),
        PadEvent::CycleGroup => app.feed(Event::CycleGroup),
        PadEvent::EStop => app.feed(Event::EStop),
        PadEvent::ReleaseStop => app.feed(Event::ReleaseStop),
        PadEvent::Unavailable(why) => tracing::warn!("no gamepad support: {why}"),
    }
}

#[cfg(not(feature = "gamepad"))]
fn feed_pad(_app: &mut App, ev: std::convert::Infallible) {
    match ev {}
}

/// "gpt-4o at 127.0.0.1:8080/v1", for the status line (never the key).
pub fn describe(client: &LlmClient) -> String {
    let c = client.config();
    let url = c
        .base_url
        .trim_start_matches("https://")
        .trim_start_matches("http://");
    format!("{} at {}", c.model, url)
}
