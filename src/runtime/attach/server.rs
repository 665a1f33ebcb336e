//! The session's end of the socket, on a thread and a tokio runtime of its own so that it
//! outlives each trial's runtime and never runs on the control loop: it accepts consoles (of
//! this user only, at most [`MAX_CONSOLES`]), sends each the latest screen whenever it changes
//! (a console that falls behind skips screens: each holds one, never a queue), and passes what
//! consoles send to the session through a bounded channel. A console that sends something
//! malformed or too large, stops reading, or goes away is closed, and only that console.

use super::place::{Place, PlaceError, current_user};
use super::wire::{
    self, ConsoleCommand, MAX_TO_CONSOLE, MAX_TO_SESSION, PROTOCOL, Screen, ToConsole, ToSession,
    WireError,
};
use std::fs::{File, OpenOptions, TryLockError};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use tokio::net::UnixStream;
use tokio::sync::{mpsc, oneshot, watch};

/// At most this many consoles at once.
pub const MAX_CONSOLES: usize = 8;

/// A console has this long to greet the session after it connects.
const GREETING: Duration = Duration::from_secs(5);

/// A console that takes a screen in no faster than this is closed: it has stopped reading.
const STALLED: Duration = Duration::from_secs(30);

/// What a console did, as the session hears of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// The console, numbered from 1 in the order they attached.
    pub console: u32,
    pub arrival: Arrival,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Arrival {
    /// It attached; `attached` consoles are attached now.
    Attached {
        attached: usize,
    },
    Command(ConsoleCommand),
    /// It is gone, and why; `attached` consoles are left.
    Left {
        reason: String,
        attached: usize,
    },
}

/// The running server: publish screens to it, take consoles' messages from it. Dropping it
/// tells every console the session ended and removes the socket.
pub struct Server {
    place: Place,
    screens: Option<watch::Sender<Arc<Screen>>>,
    messages: mpsc::Receiver<Message>,
    attached: Arc<AtomicUsize>,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Held (locked) while the session runs: a second session of the name finds it locked.
    _lock: File,
}

impl Server {
    /// Makes the socket at `place` and starts serving it: refused when the place is not
    /// private to this user, or a session of the same name runs; a socket left by a session
    /// that is gone is removed.
    pub fn start(place: Place) -> Result<Server, PlaceError> {
        let user = current_user()?;
        place.prepare_dir(user)?;
        let lock_path = place.lock();
        let lock = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o600)
            .open(&lock_path)
            .map_err(|source| PlaceError::Io {
                path: lock_path.clone(),
                source,
            })?;
        let meta = lock.metadata().map_err(|source| PlaceError::Io {
            path: lock_path.clone(),
            source,
        })?;
        super::place::check(&lock_path, (&meta).into(), user, 0o600)?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(PlaceError::AlreadyRunning {
                    socket: place.socket(),
                });
            }
            Err(TryLockError::Error(source)) => {
                return Err(PlaceError::Io {
                    path: lock_path,
                    source,
                });
            }
        }
        let socket = place.socket();
        let io = |source| PlaceError::Io {
            path: socket.clone(),
            source,
        };
        // The lock is ours, so a socket there is a stale one (its session is gone).
        if place.check_socket(user)? {
            tracing::info!("removing the stale socket {}", socket.display());
            std::fs::remove_file(&socket).map_err(io)?;
        }
        let listener = std::os::unix::net::UnixListener::bind(&socket).map_err(io)?;
        std::fs::set_permissions(&socket, std::fs::Permissions::from_mode(0o600)).map_err(io)?;
        listener.set_nonblocking(true).map_err(io)?;

        let (screens, screens_rx) =
            watch::channel(Arc::new(Screen::Waiting("The session is starting…".into())));
        let (messages_tx, messages) = mpsc::channel(64);
        let attached = Arc::new(AtomicUsize::new(0));
        let (stop, stop_rx) = oneshot::channel();
        let counter = attached.clone();
        let thread = std::thread::Builder::new()
            .name("lams-attach".into())
            .spawn(move || {
                let rt = match crate::runtime::current_thread() {
                    Ok(rt) => rt,
                    Err(e) => {
                        tracing::error!("no console server: {e}");
                        return;
                    }
                };
                rt.block_on(async move {
                    match tokio::net::UnixListener::from_std(listener) {
                        Ok(listener) => {
                            let serving = Serving {
                                user,
                                screens: screens_rx,
                                messages: messages_tx,
                                attached: counter,
                            };
                            serving.run(listener, stop_rx).await
                        }
                        Err(e) => tracing::error!("no console server: {e}"),
                    }
                });
            })
            .map_err(io)?;
        tracing::info!("consoles attach at {}", socket.display());
        Ok(Server {
            place,
            screens: Some(screens),
            messages,
            attached,
            stop: Some(stop),
            thread: Some(thread),
            _lock: lock,
        })
    }

    pub fn place(&self) -> &Place {
        &self.place
    }

    pub fn socket(&self) -> PathBuf {
        self.place.socket()
    }

    /// Consoles attached now.
    pub fn attached(&self) -> usize {
        self.attached.load(Ordering::Relaxed)
    }

    /// What the consoles show from now on (it replaces the screen before; never waits).
    pub fn publish(&self, screen: Screen) {
        if let Some(tx) = &self.screens {
            tx.send_replace(Arc::new(screen));
        }
    }

    /// The next thing a console did; never resolves once the server is gone.
    pub async fn recv(&mut self) -> Message {
        match self.messages.recv().await {
            Some(m) => m,
            None => std::future::pending().await,
        }
    }

    /// What a console did since the last call, if anything.
    pub fn try_recv(&mut self) -> Option<Message> {
        self.messages.try_recv().ok()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        // The consoles' writers see the screens end and say goodbye.
        self.screens = None;
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        let _ = std::fs::remove_file(self.place.socket());
    }
}

/// What every console's task shares.
#[derive(Clone)]
struct Serving {
    user: u32,
    screens: watch::Receiver<Arc<Screen>>,
    messages: mpsc::Sender<Message>,
    attached: Arc<AtomicUsize>,
}

impl Serving {
    async fn run(self, listener: tokio::net::UnixListener, mut stop: oneshot::Receiver<()>) {
        let mut consoles = tokio::task::JoinSet::new();
        let mut next_id = 1u32;
        loop {
            tokio::select! {
                _ = &mut stop => break,
                accepted = listener.accept() => match accepted {
                    Ok((stream, _)) => {
                        let id = next_id;
                        next_id += 1;
                        consoles.spawn(self.clone().console(id, stream));
                    }
                    Err(e) => {
                        tracing::warn!("a console could not attach: {e}");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                    }
                },
                Some(_) = consoles.join_next(), if !consoles.is_empty() => {}
            }
        }
        // Give the consoles a moment for their goodbye.
        let _ = tokio::time::timeout(Duration::from_millis(500), consoles.join_all()).await;
    }

    /// One console, from its greeting to its end.
    async fn console(self, id: u32, stream: UnixStream) {
        let (mut rd, mut wr) = stream.into_split();
        // The socket's directory keeps other users out; the peer's credentials say so again.
        let peer = wr.as_ref().peer_cred().map(|c| c.uid());
        if peer.as_ref().ok() != Some(&self.user) {
            tracing::warn!("console refused: peer user {peer:?}, not {}", self.user);
            return;
        }
        if self.attached.load(Ordering::Relaxed) >= MAX_CONSOLES {
            let bye = ToConsole::Bye {
                reason: format!("{MAX_CONSOLES} consoles are attached already"),
            };
            let _ = wire::write(&mut wr, &bye, MAX_TO_CONSOLE).await;
            return;
        }
        let welcome = ToConsole::Welcome {
            protocol: PROTOCOL,
            lams: env!("CARGO_PKG_VERSION").to_string(),
        };
        if let Err(e) = wire::write(&mut wr, &welcome, MAX_TO_CONSOLE).await {
            tracing::info!("console {id}: {e}");
            return;
        }
        let hello = tokio::time::timeout(GREETING, wire::read(&mut rd, MAX_TO_SESSION)).await;
        let greeted = match hello {
            Ok(Ok(Some(ToSession::Hello { protocol }))) if protocol == PROTOCOL => Ok(()),
            Ok(Ok(Some(ToSession::Hello { protocol }))) => Err(WireError::Protocol {
                ours: PROTOCOL,
                theirs: protocol,
            }),
            Ok(Ok(_)) | Err(_) => Err(WireError::NoGreeting),
            Ok(Err(e)) => Err(e),
        };
        if let Err(e) = greeted {
            tracing::info!("console {id} refused: {e}");
            let bye = ToConsole::Bye {
                reason: e.to_string(),
            };
            let _ = wire::write(&mut wr, &bye, MAX_TO_CONSOLE).await;
            return;
        }
        let attached = self.attached.fetch_add(1, Ordering::Relaxed) + 1;
        tracing::info!("console {id} attached ({attached} now)");
        let tell = |arrival| {
            self.messages.try_send(Message {
                console: id,
                arrival,
            })
        };
        let _ = tell(Arrival::Attached { attached });
        let (bye_tx, bye_rx) = oneshot::channel();
        let mut writer = tokio::spawn(send_screens(wr, self.screens.clone(), bye_rx));
        let reason = tokio::select! {
            reason = read_commands(id, &mut rd, &self.messages) => {
                let _ = bye_tx.send(reason.clone());
                let _ = tokio::time::timeout(Duration::from_secs(1), &mut writer).await;
                reason
            }
            written = &mut writer => written.unwrap_or_else(|e| e.to_string()),
        };
        let attached = self.attached.fetch_sub(1, Ordering::Relaxed) - 1;
        tracing::info!("console {id} left: {reason} ({attached} left)");
        let _ = tell(Arrival::Left { reason, attached });
    }
}

/// Passes console `id`'s commands on to `messages` until it closes or sends what it must not
/// (something malformed or too large, a second greeting); returns why it ended. Waits only for
/// the console's bytes and for room in `messages`.
pub async fn read_commands(
    id: u32,
    rd: &mut (impl tokio::io::AsyncRead + Unpin),
    messages: &mpsc::Sender<Message>,
) -> String {
    loop {
        match wire::read::<ToSession>(rd, MAX_TO_SESSION).await {
            Ok(Some(ToSession::Command(command))) => {
                let message = Message {
                    console: id,
                    arrival: Arrival::Command(command),
                };
                if messages.send(message).await.is_err() {
                    return "the session ended".into();
                }
            }
            Ok(Some(ToSession::Hello { .. })) => return "it greeted twice".into(),
            Ok(None) => return "it closed the connection".into(),
            Err(e) => return e.to_string(),
        }
    }
}

/// Sends the console the latest screen each time it changes, until the session ends (the
/// screens' sender is gone) or the reader says why the console is closed; a goodbye last.
async fn send_screens(
    mut wr: tokio::net::unix::OwnedWriteHalf,
    mut screens: watch::Receiver<Arc<Screen>>,
    mut bye: oneshot::Receiver<String>,
) -> String {
    loop {
        let screen = screens.borrow_and_update().clone();
        let frame = match wire::encode(&ToConsole::Screen((*screen).clone()), MAX_TO_CONSOLE) {
            Ok(frame) => frame,
            Err(e) => {
                // Too large to send: the console keeps the screen before until a smaller one.
                tracing::error!("a screen could not be sent: {e}");
                Vec::new()
            }
        };
        if !frame.is_empty() {
            use tokio::io::AsyncWriteExt;
            match tokio::time::timeout(STALLED, wr.write_all(&frame)).await {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return format!("it cannot be written to: {e}"),
                Err(_) => return format!("it read nothing for {} s", STALLED.as_secs()),
            }
        }
        let reason = tokio::select! {
            biased;
            reason = &mut bye => reason.unwrap_or_default(),
            changed = screens.changed() => match changed {
                Ok(()) => continue,
                Err(_) => "the session ended".to_string(),
            },
        };
        let bye = ToConsole::Bye {
            reason: reason.clone(),
        };
        let _ = tokio::time::timeout(
            Duration::from_secs(1),
            wire::write(&mut wr, &bye, MAX_TO_CONSOLE),
        )
        .await;
        return reason;
    }
}
