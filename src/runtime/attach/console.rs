//! `lams attach`: the experimenter's console on a running session. [`Console`] is its state,
//! pure: the latest screen the session sent, drawn with the same app and study screen as the
//! session's own terminal, and the keys that become commands for the session. [`connect`]
//! opens the socket and greets the session; [`run`] is the terminal around both.

use super::place::{Place, PlaceError, current_user};
use super::wire::{
    self, ConsoleCommand, MAX_TO_CONSOLE, MAX_TO_SESSION, PROTOCOL, Screen, StudyStep, ToConsole,
    ToSession, WireError,
};
use crate::core::Time;
use crate::store::config::Keyboard;
use crate::tui::app::App;
use crate::tui::keymap::{self, KeyCommand, KeyScope};
use crate::tui::study_screen::{StudyChoice, StudyScreen};
use crate::tui::theme::Theme;
use crossterm::event::{Event as TermEvent, EventStream, KeyEvent, KeyEventKind};
use futures_util::StreamExt;
use ratatui::Frame;
use std::time::{Duration, Instant};
use tokio::net::UnixStream;
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};

/// What a key did on the console.
#[derive(Debug, Default, PartialEq)]
pub struct Outcome {
    /// For the session, in order.
    pub commands: Vec<ConsoleCommand>,
    /// Close this console (the session goes on).
    pub detach: bool,
    /// The console's own state changed: draw again.
    pub redraw: bool,
}

/// A console between the screens the session sends and the keys the experimenter presses.
pub struct Console {
    keyboard: Keyboard,
    app: App,
    screen: Option<Screen>,
    /// The study screen as shown here (its skip reason typed here).
    study: Option<StudyScreen>,
}

impl Console {
    pub fn new(keyboard: &Keyboard) -> Console {
        Console {
            keyboard: *keyboard,
            app: App::console(keyboard),
            screen: None,
            study: None,
        }
    }

    /// The app of the trial screen (its help, its rule editor).
    pub fn app(&self) -> &App {
        &self.app
    }

    /// The latest screen, if one came.
    pub fn screen(&self) -> Option<&Screen> {
        self.screen.as_ref()
    }

    /// Takes in the session's latest screen. A new trial starts with a fresh app (no editor
    /// left open on the trial before).
    pub fn show(&mut self, screen: Screen) {
        match &screen {
            Screen::Trial(s) => {
                let same_trial = matches!(&self.screen, Some(Screen::Trial(before))
                    if (&before.view.task, before.view.layout, before.view.trial, &before.view.method)
                        == (&s.view.task, s.view.layout, s.view.trial, &s.view.method));
                if !same_trial {
                    self.app = App::console(&self.keyboard);
                }
                self.study = None;
            }
            Screen::Study(shown) => match self.study.as_mut() {
                Some(study) => study.follow((**shown).clone()),
                None => self.study = Some((**shown).clone().on_console()),
            },
            Screen::Waiting(_) => self.study = None,
        }
        self.screen = Some(screen);
    }

    /// One key at `now`.
    pub fn key(&mut self, key: KeyEvent, now: Time) -> Outcome {
        match (&self.screen, self.study.as_mut()) {
            (Some(Screen::Trial(snapshot)), _) => {
                let reaction = self.app.key(key, now, snapshot.as_ref());
                let mut out = Outcome {
                    redraw: reaction.redraw,
                    ..Outcome::default()
                };
                for event in &reaction.events {
                    if *event == crate::session::Event::Quit {
                        out.detach = true;
                    }
                    out.commands.extend(ConsoleCommand::from_event(event));
                }
                if reaction.toggle_participant_blind {
                    out.commands.push(ConsoleCommand::ToggleBlind);
                }
                out
            }
            (Some(Screen::Study(_)), Some(study)) => study_key(study, key),
            _ => {
                if key.kind != KeyEventKind::Press {
                    return Outcome::default();
                }
                match keymap::command(KeyScope::Main, &key) {
                    Some(KeyCommand::EStop) => Outcome {
                        commands: vec![ConsoleCommand::EStop],
                        ..Outcome::default()
                    },
                    Some(KeyCommand::Quit) => Outcome {
                        detach: true,
                        ..Outcome::default()
                    },
                    _ => Outcome::default(),
                }
            }
        }
    }

    /// Draws the latest screen on the whole frame.
    pub fn draw(&mut self, theme: &Theme, frame: &mut Frame) {
        match (&self.screen, &self.study) {
            (Some(Screen::Trial(snapshot)), _) => self.app.draw(snapshot.as_ref(), theme, frame),
            (Some(Screen::Study(_)), Some(study)) => study.render(theme, frame),
            (Some(Screen::Waiting(text)), _) => crate::tui::render_waiting(text, theme, frame),
            _ => crate::tui::render_waiting("Waiting for the session…", theme, frame),
        }
    }
}

/// A key on the study screen: its choices as commands, but the stops first; `q` closes the
/// console instead of pausing the study, and `h` (homing) is for the terminal at the arm.
fn study_key(study: &mut StudyScreen, key: KeyEvent) -> Outcome {
    let command = |c| Outcome {
        commands: vec![c],
        redraw: true,
        ..Outcome::default()
    };
    if key.kind != KeyEventKind::Press {
        return Outcome::default();
    }
    let blind = study.blind;
    let choice = study.key(key);
    if study.blind != blind {
        return command(ConsoleCommand::ToggleBlind);
    }
    match choice {
        StudyChoice::Nothing | StudyChoice::Home(_) => Outcome {
            redraw: true,
            ..Outcome::default()
        },
        StudyChoice::EStop => command(ConsoleCommand::EStop),
        StudyChoice::ReleaseStop => command(ConsoleCommand::ReleaseStop),
        StudyChoice::Start => command(ConsoleCommand::Study(StudyStep::Start)),
        StudyChoice::RepeatLast => command(ConsoleCommand::Study(StudyStep::RepeatLast)),
        StudyChoice::Skip(reason) => command(ConsoleCommand::Study(StudyStep::Skip(reason))),
        StudyChoice::Override => command(ConsoleCommand::Study(StudyStep::Override)),
        StudyChoice::Undo => command(ConsoleCommand::Study(StudyStep::Undo)),
        StudyChoice::Pause => Outcome {
            detach: true,
            ..Outcome::default()
        },
    }
}

/// A console's connection to the session, greeted: read screens from one half, send commands
/// on the other.
pub struct Link {
    pub screens: OwnedReadHalf,
    pub commands: OwnedWriteHalf,
    /// The session's lams version.
    pub lams: String,
}

/// Connects to the session at `place` (checked: this user's, private) and greets it.
pub async fn connect(place: &Place) -> Result<Link, ConnectError> {
    let user = current_user()?;
    place.check_dir(user)?;
    let socket = place.socket();
    if !place.check_socket(user)? {
        return Err(PlaceError::NoSession {
            looked: vec![socket],
        }
        .into());
    }
    let stream = UnixStream::connect(&socket).await.map_err(|e| {
        if e.kind() == std::io::ErrorKind::ConnectionRefused {
            ConnectError::Gone(socket.display().to_string())
        } else {
            ConnectError::Place(PlaceError::Io {
                path: socket.clone(),
                source: e,
            })
        }
    })?;
    let (mut screens, mut commands) = stream.into_split();
    let first = tokio::time::timeout(
        Duration::from_secs(5),
        wire::read::<ToConsole>(&mut screens, MAX_TO_CONSOLE),
    )
    .await
    .map_err(|_| WireError::NoGreeting)??;
    let lams = match first {
        Some(ToConsole::Welcome { protocol, lams }) if protocol == PROTOCOL => lams,
        Some(ToConsole::Welcome { protocol, .. }) => {
            return Err(WireError::Protocol {
                ours: PROTOCOL,
                theirs: protocol,
            }
            .into());
        }
        Some(ToConsole::Bye { reason }) => return Err(ConnectError::Refused(reason)),
        _ => return Err(WireError::NoGreeting.into()),
    };
    let hello = ToSession::Hello { protocol: PROTOCOL };
    wire::write(&mut commands, &hello, MAX_TO_SESSION).await?;
    Ok(Link {
        screens,
        commands,
        lams,
    })
}

/// What the console reads next from the session.
#[derive(Debug)]
pub enum Heard {
    Screen(Screen),
    /// The session closed this console, and why.
    Bye(String),
}

/// The next screen or goodbye from the session; `None` when the connection closed without a
/// word.
pub async fn next(
    screens: &mut (impl tokio::io::AsyncRead + Unpin),
) -> Result<Option<Heard>, WireError> {
    loop {
        match wire::read::<ToConsole>(screens, MAX_TO_CONSOLE).await? {
            Some(ToConsole::Screen(s)) => return Ok(Some(Heard::Screen(s))),
            Some(ToConsole::Bye { reason }) => return Ok(Some(Heard::Bye(reason))),
            Some(ToConsole::Welcome { .. }) => continue,
            None => return Ok(None),
        }
    }
}

/// Sends `command` to the session.
pub async fn send(commands: &mut OwnedWriteHalf, command: ConsoleCommand) -> Result<(), WireError> {
    wire::write(commands, &ToSession::Command(command), MAX_TO_SESSION).await
}

/// Why a console could not attach.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    #[error(transparent)]
    Place(#[from] PlaceError),
    #[error("no session runs at {0} any more (its socket is left from one that is gone)")]
    Gone(String),
    #[error("the session refused this console: {0}")]
    Refused(String),
    #[error("the session did not talk as lams does: {0}")]
    Wire(#[from] WireError),
}

/// How a console ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ended {
    /// The experimenter closed it (q); the session goes on.
    Detached,
    /// The session closed it, and why.
    Closed(String),
}

/// The console on this terminal until the experimenter closes it or the session does.
pub fn run(place: &Place, theme: &Theme, keyboard: &Keyboard) -> color_eyre::Result<Ended> {
    crate::runtime::current_thread()?.block_on(run_async(place, theme, keyboard))
}

async fn run_async(place: &Place, theme: &Theme, keyboard: &Keyboard) -> color_eyre::Result<Ended> {
    use color_eyre::eyre::WrapErr;
    use tokio::signal::unix::{SignalKind, signal};
    let link = connect(place).await?;
    tracing::info!(
        "attached to {} (lams {})",
        place.socket().display(),
        link.lams
    );
    let Link {
        mut screens,
        mut commands,
        ..
    } = link;
    // Screens are read as they come, keeping the latest only.
    let (latest_tx, mut latest) = tokio::sync::watch::channel(None::<Screen>);
    let reader = tokio::spawn(async move {
        loop {
            match next(&mut screens).await {
                Ok(Some(Heard::Screen(s))) => {
                    if latest_tx.send(Some(s)).is_err() {
                        return String::new();
                    }
                }
                Ok(Some(Heard::Bye(reason))) => return reason,
                Ok(None) => return "the session closed the connection".into(),
                Err(e) => return e.to_string(),
            }
        }
    });
    let (cmd_tx, mut cmd_rx) = tokio::sync::mpsc::unbounded_channel::<ConsoleCommand>();
    let writer = tokio::spawn(async move {
        while let Some(c) = cmd_rx.recv().await {
            if let Err(e) = send(&mut commands, c).await {
                return e.to_string();
            }
        }
        String::new()
    });

    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sighup = signal(SignalKind::hangup())?;
    let mut terminal = ratatui::try_init().wrap_err("cannot set up the terminal")?;
    let _guard = super::super::TerminalGuard { enhanced: false };
    let mut console = Console::new(keyboard);
    let mut events = EventStream::new();
    let t0 = Instant::now();
    let mut dirty = true;
    let mut frame = tokio::time::interval(super::super::FRAME);
    let mut reader = reader;
    let mut writer = writer;
    let ended = loop {
        tokio::select! {
            _ = frame.tick() => {
                if dirty {
                    terminal.draw(|f| console.draw(theme, f))?;
                    dirty = false;
                }
            }
            changed = latest.changed() => {
                if changed.is_ok() && let Some(s) = latest.borrow_and_update().clone() {
                    console.show(s);
                    dirty = true;
                }
            }
            ev = events.next() => match ev {
                Some(Ok(TermEvent::Key(key))) => {
                    let out = console.key(key, t0.elapsed());
                    for c in out.commands {
                        let _ = cmd_tx.send(c);
                    }
                    dirty |= out.redraw;
                    if out.detach {
                        break Ended::Detached;
                    }
                }
                Some(Ok(TermEvent::Resize(..))) => dirty = true,
                Some(Ok(_)) => {}
                Some(Err(_)) | None => break Ended::Detached,
            },
            reason = &mut reader => break Ended::Closed(reason.unwrap_or_default()),
            reason = &mut writer => break Ended::Closed(reason.unwrap_or_default()),
            _ = sigterm.recv() => break Ended::Detached,
            _ = sighup.recv() => break Ended::Detached,
        }
    };
    Ok(ended)
}
