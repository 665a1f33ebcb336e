//! The only place with tokio tasks and devices: turns key presses, gamepad input, arm state,
//! signals and the clock into session events, performs the session's effects, and draws.
//! Every way out — quit, Ctrl-C, SIGTERM, SIGHUP, an error, a panic — stops the arm first and
//! restores the terminal.

pub mod engine;
#[cfg(feature = "gamepad")]
pub mod gamepad;
pub mod headless;
pub mod keyboard;

use crate::arm::ArmBackend;
use crate::arm::kortex::KortexArm;
use crate::arm::safety::Safe;
use crate::arm::sim::SimArm;
use crate::llm::LlmClient;
use crate::session::methods::{Method, MethodSetup};
use crate::session::{Command, Event, InputSource};
use crate::store::config::Config;
use crate::store::task::Task;
use crate::tui::rule_editor::{self, AppKey, EditorOutcome, RuleEditor};
use crate::tui::theme::Theme;
use crate::tui::{self};
use color_eyre::eyre::{Result, WrapErr};
use crossterm::event::{Event as TermEvent, EventStream, KeyEventKind, KeyboardEnhancementFlags};
use engine::{Engine, EngineOptions};
use futures_util::StreamExt;
use keyboard::{KeyCommand, KeyStick, command_for};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio::signal::unix::{SignalKind, signal};

/// Frames are drawn at most this often (SSH links are slow).
const FRAME: Duration = Duration::from_millis(33);

/// What `lams run` was asked to do.
pub struct RunOptions {
    pub config: Config,
    pub config_dir: Option<PathBuf>,
    pub task: Task,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: Method,
    pub theme: Theme,
    /// What the method starts from (prompts, settings, what was learned before).
    pub method_setup: MethodSetup,
    /// The LLM, or why there is none (lams then runs offline: LLM methods keep their mode).
    pub llm: std::result::Result<LlmClient, String>,
    /// Where the method's learning is saved (per participant and task).
    pub learning_path: Option<PathBuf>,
    /// Shown on the status line once the screen is up.
    pub notices: Vec<String>,
    /// The trial's session log.
    pub session_log: Option<crate::store::session_log::SessionLog>,
    /// Wait for the experimenter (t) before the trial starts.
    pub wait_start: bool,
}

pub fn run(opts: RunOptions) -> Result<()> {
    // The arm is reached before the screen is taken, so a wrong address or password is said
    // plainly; every backend runs under the safety layer.
    let backend: Box<dyn ArmBackend> = match &opts.config.arm[..] {
        "kortex" => {
            let mut k = opts.config.kortex.clone();
            k.apply_env();
            eprintln!("lams: connecting to the arm at {}…", k.address());
            Box::new(KortexArm::connect(k, Duration::from_secs(5))?)
        }
        _ => Box::new(SimArm::new(
            opts.config.sim,
            opts.task.start,
            opts.task.start_gripper,
        )),
    };
    let arm = Safe::new(backend, opts.config.safety)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(run_async(opts, Box::new(arm)))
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

async fn run_async(opts: RunOptions, arm: Box<dyn ArmBackend>) -> Result<()> {
    let t0 = Instant::now();
    let now = move || t0.elapsed();
    let config = opts.config;
    let (mut app, mut answers_rx) = Engine::new(EngineOptions {
        task: opts.task,
        layout: opts.layout,
        trial: opts.trial,
        method: opts.method,
        method_setup: opts.method_setup,
        control: config.control,
        stick: config.stick,
        speeds: config.speeds,
        arm,
        llm: opts.llm,
        learning_path: opts.learning_path,
        session_log: opts.session_log,
    })
    .wrap_err("cannot start the session")?;
    let mut help = false;
    let mut blind = false;
    // The rule editor, when open, and the rules it was last given.
    let mut editor: Option<RuleEditor> = None;
    let mut editor_rules: Vec<String> = Vec::new();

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
    if opts.wait_start {
        app.feed(Event::Notice("Waiting: press t to start the trial".into()));
    } else {
        app.feed(Event::Start);
    }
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
                app.poll_arm(t);
                let stick = keys.stick(t);
                app.feed(Event::Stick(InputSource::Keyboard, stick));
                app.feed(Event::Tick(t));
                if app.dirty && last_draw.is_none_or(|d| d.elapsed() >= FRAME) {
                    let mut view = app.session.view();
                    view.help = help;
                    if blind {
                        // The participant must not know which method runs.
                        view.method = "hidden".into();
                    }
                    if let Some(ed) = editor.as_mut() {
                        // The rule writer revised the rules while the editor was open.
                        let now_rules = app.session.stored_rules();
                        if now_rules != editor_rules {
                            ed.update(now_rules.clone(), app.session.examples());
                            editor_rules = now_rules;
                        }
                    }
                    terminal.draw(|f| {
                        tui::render(&view, &opts.theme, f);
                        if let Some(ed) = &editor {
                            ed.render(&opts.theme, f, rule_editor::editor_area(f.area()));
                        }
                    })?;
                    app.dirty = false;
                    last_draw = Some(Instant::now());
                }
            }
            ev = events.next() => match ev {
                Some(Ok(TermEvent::Key(key))) => {
                    if let Some(ed) = editor.as_mut() {
                        // The editor has the keys first; what it leaves are the stops and quit.
                        match ed.key(key) {
                            EditorOutcome::Ignored => match rule_editor::app_key(&key) {
                                Some(AppKey::EStop) => {
                                    keys.release_all();
                                    app.feed(Event::EStop);
                                }
                                Some(AppKey::ReleaseStop) => app.feed(Event::ReleaseStop),
                                Some(AppKey::Quit) => app.feed(Event::Quit),
                                None => {}
                            },
                            EditorOutcome::Nothing => app.dirty = true,
                            EditorOutcome::Changed(rules) => {
                                editor_rules = rules.clone();
                                app.feed(Event::Experimenter(Command::SetRules(rules)));
                                app.dirty = true;
                            }
                            EditorOutcome::Close => {
                                editor = None;
                                app.dirty = true;
                            }
                        }
                        continue;
                    }
                    let Some(command) = command_for(&key) else { continue };
                    let t = now();
                    match command {
                        KeyCommand::Push(d) => {
                            if !help {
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
                            help = !help;
                            keys.release_all();
                            app.dirty = true;
                        }
                        KeyCommand::EndTrial if !app.session.started() => app.feed(Event::Start),
                        KeyCommand::EndTrial => app.feed(Event::Experimenter(Command::EndTrial)),
                        KeyCommand::MarkGraspOrRelease => {
                            let held = app.session.scene().held().is_some();
                            let c = if held { Command::MarkRelease } else { Command::MarkGrasp };
                            app.feed(Event::Experimenter(c));
                        }
                        KeyCommand::ResetLayout => app.feed(Event::Experimenter(Command::ResetLayout)),
                        KeyCommand::EditRules => {
                            keys.release_all();
                            editor_rules = app.session.stored_rules();
                            editor = Some(RuleEditor::new(editor_rules.clone(), app.session.examples()));
                            app.dirty = true;
                        }
                        KeyCommand::ToggleBlind => {
                            blind = !blind;
                            app.dirty = true;
                        }
                        KeyCommand::CloseHelp => {
                            help = false;
                            app.dirty = true;
                        }
                        KeyCommand::Quit => {
                            if help && key.code != crossterm::event::KeyCode::Char('c') {
                                help = false;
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
fn feed_pad(app: &mut Engine, ev: gamepad::PadEvent) {
    use gamepad::PadEvent;
    match ev {
        PadEvent::Connected(name) => app.feed(Event::InputConnected(InputSource::Gamepad, name)),
        PadEvent::Disconnected(name) => {
            app.arm.set_deadman(false);
            app.feed(Event::InputLost(InputSource::Gamepad, name))
        }
        PadEvent::Stick(s) => app.feed(Event::Stick(InputSource::Gamepad, s)),
        PadEvent::DPad(d) => app.feed(Event::DPad(d)),
        PadEvent::CycleGroup => app.feed(Event::CycleGroup),
        PadEvent::EStop => app.feed(Event::EStop),
        PadEvent::ReleaseStop => app.feed(Event::ReleaseStop),
        PadEvent::Deadman(held) => app.arm.set_deadman(held),
        PadEvent::Unavailable(why) => tracing::warn!("no gamepad support: {why}"),
    }
}

#[cfg(not(feature = "gamepad"))]
fn feed_pad(_app: &mut Engine, ev: std::convert::Infallible) {
    match ev {}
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
