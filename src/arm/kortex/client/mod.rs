//! The client task: one connection at a time to the arm, with login (`login`), single-level
//! servoing, pipelined RPCs, pose and gripper polling, the caller-silence backstop, and
//! reconnects with backoff. It runs on the `KortexArm`'s own thread and talks to it through
//! `Shared` and a command channel.

mod login;
mod payload;

use super::frame::{Frame, FrameError, FrameType, FunctionUid, Header};
use super::{KortexConfig, SharedRef, ToClient, lock};
use crate::arm::ArmCommand;
use crate::arm::link::{mark_down, wait_out};
use crate::core::Pose;
use crate::core::Twist;
pub use login::Refusal;
use login::refusal;
use payload::{decode_gripper, decode_pose, gripper_request, twist_command, zero_twist};
use std::collections::HashMap;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::tcp::OwnedWriteHalf;
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior, interval, timeout};

/// Kinova's SDK sends a KeepAlive when it has sent nothing for this long.
const KEEP_ALIVE: Duration = Duration::from_millis(150);
/// A write that takes longer than this means the arm stopped reading.
const WRITE_TIMEOUT: Duration = Duration::from_millis(500);
/// How long CloseSession may take at exit.
const CLOSE_WAIT: Duration = Duration::from_millis(300);
/// Sub-error ROBOT_NOT_MOVING: the arm refuses Stop when it is already still; not a fault.
const ROBOT_NOT_MOVING: u32 = 19;
/// Sub-errors INVALID_SESSION and INVALID_USER_SESSION_ACCESS (`Errors.proto`): the arm no
/// longer knows lams' session (it timed out, or the arm restarted its session manager) while
/// the TCP link may still be open. Every later request would be refused the same way, so the
/// connection is treated as lost: closed, reopened, logged in anew, Stop first.
const SESSION_GONE: [u32; 2] = [12, 54];
/// Sub-error SESSION_NOT_IN_CONTROL: another session (Kinova's Web App, a second program)
/// holds control of the arm in single-level servoing, so lams' commands are ignored.
const NOT_IN_CONTROL: u32 = 130;
/// What the status line says for [`NOT_IN_CONTROL`]: the cause and the remedy, not a code.
pub(super) const NOT_IN_CONTROL_TEXT: &str = "another controller holds the arm (Kinova's Web \
     App or a second program): release control there (in the Web App, close its joystick or \
     Cartesian control panel, or log it out), then press Enter to clear this";

/// Requests the arm may be slow to answer under load (Kinova's own client waits 10 s for
/// any answer): these get `slow_rpc_timeout_ms`, so a slow ClearFaults does not look like a
/// lost link. The twist path, polls, Stop and the e-stop keep the short `rpc_timeout_ms`.
const SLOW_CALLS: [FunctionUid; 4] = [
    FunctionUid::CREATE_SESSION,
    FunctionUid::SET_SERVOING_MODE,
    FunctionUid::CLEAR_FAULTS,
    FunctionUid::CLOSE_SESSION,
];

/// How long an answer to `function` may take before the link counts as lost.
pub(super) fn rpc_timeout(config: &KortexConfig, function: FunctionUid) -> Duration {
    if SLOW_CALLS.contains(&function) {
        Duration::from_millis(config.slow_rpc_timeout_ms)
    } else {
        Duration::from_millis(config.rpc_timeout_ms)
    }
}

/// Why a connection ended.
enum End {
    Shutdown,
    Lost(LinkError),
}

/// Why the link to the arm went down; shown to the user as the link's state.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("no answer from {address} within {ms} ms")]
    ConnectTimeout { address: String, ms: u64 },
    #[error("cannot connect to {address}: {source}")]
    Connect {
        address: String,
        source: std::io::Error,
    },
    /// `user` is sanitized: it is shown as the arm's own text would be.
    #[error("login refused for user '{user}': wrong user name or password")]
    LoginRefused { user: String },
    /// The arm refused a request the connection cannot do without; its own description.
    #[error("{0}")]
    Refused(String),
    /// The arm no longer knows the session (see [`SESSION_GONE`]); its own description.
    #[error("the arm ended lams' session ({0}); logging in again")]
    SessionLost(String),
    #[error("cannot encode {function}: {error}")]
    Encode {
        function: FunctionUid,
        error: FrameError,
    },
    #[error("the arm stopped reading (write timed out)")]
    WriteTimeout,
    #[error("cannot send to the arm: {0}")]
    Send(std::io::Error),
    /// A request during login went unanswered.
    #[error("no answer to {function} within {ms} ms")]
    NoAnswer { function: FunctionUid, ms: u128 },
    /// A pipelined request has been waiting longer than the RPC timeout.
    #[error("no answer to {function} for {ms} ms")]
    Overdue { function: FunctionUid, ms: u128 },
    #[error("the arm closed the connection")]
    Closed,
    #[error("bad frame from the arm: {0}")]
    BadFrame(FrameError),
    #[error("the arm's pose does not decode: {0}")]
    PoseDecode(prost::DecodeError),
    #[error("the arm reported a pose with a non-finite number")]
    PoseNotFinite,
    #[error("the arm's gripper reading does not decode: {0}")]
    GripperDecode(prost::DecodeError),
    #[error("the arm reported a non-finite gripper position")]
    GripperNotFinite,
}

/// What a response from the arm says, read against the request it answers.
#[derive(Debug)]
pub enum Answer {
    /// The arm refused the request: its sub-error code and its own description.
    Refused(Refusal),
    /// The measured pose, in lams' units.
    Pose(Pose),
    /// The measured gripper position, 0 open to 1 closed.
    Gripper(f64),
    /// Done, with nothing to read.
    Done,
}

/// Reads the arm's response `f` to a request for `function`: a refusal if its header carries
/// an error code, else the pose or gripper reading it carries. A reading that does not decode
/// is an error (the client drops the connection on it).
pub fn read_answer(function: FunctionUid, f: &Frame) -> Result<Answer, LinkError> {
    if let Some(r) = refusal(function, f) {
        return Ok(Answer::Refused(r));
    }
    Ok(match function {
        FunctionUid::GET_MEASURED_CARTESIAN_POSE => Answer::Pose(decode_pose(&f.payload)?),
        FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT => Answer::Gripper(decode_gripper(&f.payload)?),
        _ => Answer::Done,
    })
}

/// What the client carries from one connection to the next.
struct Carry {
    /// An e-stop asked for while the link was down: applied right after the next login.
    estop_pending: bool,
}

pub(super) async fn run(
    config: KortexConfig,
    mut rx: mpsc::UnboundedReceiver<ToClient>,
    shared: SharedRef,
) {
    let mut carry = Carry {
        estop_pending: false,
    };
    let min = Duration::from_millis(config.reconnect_min_ms);
    let max = Duration::from_millis(config.reconnect_max_ms);
    let mut backoff = min;
    loop {
        let end = match Conn::open(&config, &shared, &mut carry).await {
            Ok(conn) => {
                backoff = min;
                conn.serve(&config, &mut rx, &shared, &mut carry).await
            }
            Err(reason) => End::Lost(reason),
        };
        match end {
            End::Shutdown => return,
            End::Lost(reason) => {
                tracing::warn!("arm link down: {reason}");
                mark_down(&shared, reason.to_string());
            }
        }
        // An e-stop is remembered for the next connection; motion is dropped.
        if !wait_out(&mut rx, backoff, |command| {
            note_while_down(command, &mut carry)
        })
        .await
        {
            return;
        }
        backoff = (backoff * 2).min(max);
    }
}

fn note_while_down(command: ArmCommand, carry: &mut Carry) {
    match command {
        ArmCommand::EmergencyStop => carry.estop_pending = true,
        ArmCommand::ClearFaults => carry.estop_pending = false,
        ArmCommand::Move(_) | ArmCommand::Stop => {}
    }
}

/// One live connection.
struct Conn {
    writer: OwnedWriteHalf,
    frames: mpsc::Receiver<Result<Frame, FrameError>>,
    reader: tokio::task::JoinHandle<()>,
    session_id: u16,
    next_id: u16,
    /// Requests awaiting their response: message id → function and when it was sent.
    pending: HashMap<u16, (FunctionUid, Instant)>,
    last_sent: Instant,
    epoch: u64,
    /// The twist the arm executes, as far as lams told it.
    twist: Twist,
    gripper_sent: f64,
    last_motion_command: Instant,
    skipped: Skipped,
}

/// Frames the client skips: a Raw, Ping, Pong or Notification frame, a frame of a type
/// `Frame.proto` does not name, a response to a request lams did not send or no longer
/// awaits. Kinova's own client logs these and carries on; so does lams. Each kind is logged
/// as a warning the first time on a connection, then only counted (at debug level), so an arm
/// that sends its session status as raw frames at 1 kHz does not flood the log.
#[derive(Default)]
pub(super) struct Skipped {
    seen: std::collections::HashSet<String>,
    count: u64,
}

impl Skipped {
    fn skip(&mut self, f: &Frame, why: &str) {
        self.count += 1;
        let kind = format!(
            "{:?} frame for {}{why}",
            f.header.frame_type, f.header.function
        );
        if self.seen.len() < 64 && self.seen.insert(kind.clone()) {
            tracing::warn!("skipped a {kind} (message id {})", f.header.message_id);
        } else {
            tracing::debug!("skipped a {kind}; {} frames skipped so far", self.count);
        }
    }
}

impl Drop for Conn {
    fn drop(&mut self) {
        self.reader.abort();
    }
}

impl Conn {
    /// Sends a request; returns its message id.
    async fn send(&mut self, function: FunctionUid, payload: Vec<u8>) -> Result<u16, LinkError> {
        // Message ids wrap within their 16 bits; 0 is skipped so that it never names a request.
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let id = self.next_id;
        let f = Frame::new(Header::request(function, self.session_id, id), payload);
        let bytes = f
            .encode()
            .map_err(|error| LinkError::Encode { function, error })?;
        match timeout(WRITE_TIMEOUT, self.writer.write_all(&bytes)).await {
            Err(_) => return Err(LinkError::WriteTimeout),
            Ok(Err(e)) => return Err(LinkError::Send(e)),
            Ok(Ok(())) => {}
        }
        let now = Instant::now();
        self.pending.insert(id, (function, now));
        self.last_sent = now;
        Ok(id)
    }

    async fn serve(
        mut self,
        config: &KortexConfig,
        rx: &mut mpsc::UnboundedReceiver<ToClient>,
        shared: &SharedRef,
        carry: &mut Carry,
    ) -> End {
        let mut tick = interval(Duration::from_secs_f64(1.0 / config.poll_hz));
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let command_timeout = Duration::from_millis(config.command_timeout_ms);
        loop {
            let step = tokio::select! {
                // Commands first: an e-stop never waits behind polling.
                biased;
                msg = rx.recv() => match msg {
                    None | Some(ToClient::Shutdown) => {
                        self.close().await;
                        return End::Shutdown;
                    }
                    Some(first) => {
                        let mut batch = vec![first];
                        while let Ok(more) = rx.try_recv() {
                            batch.push(more);
                        }
                        self.commands(batch, config, shared, carry).await
                    }
                },
                frame = self.frames.recv() => match frame {
                    None => Err(LinkError::Closed),
                    Some(Err(e)) => Err(LinkError::BadFrame(e)),
                    Some(Ok(f)) => self.received(f, shared),
                },
                _ = tick.tick() => self.on_tick(config, command_timeout, shared).await,
            };
            match step {
                Ok(true) => {
                    self.close().await;
                    return End::Shutdown;
                }
                Ok(false) => {}
                Err(reason) => return End::Lost(reason),
            }
        }
    }

    /// Performs a batch of queued commands. Returns `true` when asked to shut down.
    async fn commands(
        &mut self,
        batch: Vec<ToClient>,
        config: &KortexConfig,
        shared: &SharedRef,
        carry: &mut Carry,
    ) -> Result<bool, LinkError> {
        let mut commands = Vec::with_capacity(batch.len());
        let mut shutdown = false;
        for msg in batch {
            match msg {
                ToClient::Shutdown => shutdown = true,
                ToClient::Command { epoch, command } => {
                    let current = epoch == self.epoch;
                    match command {
                        // Motion queued on an earlier connection is never executed.
                        ArmCommand::Move(_) | ArmCommand::Stop if !current => {}
                        c => commands.push(c),
                    }
                }
            }
        }
        // An e-stop goes out first; whatever was queued before it is moot.
        if let Some(last_estop) = commands
            .iter()
            .rposition(|c| *c == ArmCommand::EmergencyStop)
        {
            self.send(FunctionUid::APPLY_EMERGENCY_STOP, Vec::new())
                .await?;
            self.set_twist(Twist::ZERO, shared);
            commands.drain(..=last_estop);
        }
        for (i, c) in commands.iter().enumerate() {
            match c {
                ArmCommand::Move(t) => {
                    // Of several twists in a row only the newest matters.
                    if matches!(commands.get(i + 1), Some(ArmCommand::Move(_))) {
                        continue;
                    }
                    self.motion(*t, config, shared).await?;
                }
                ArmCommand::Stop => self.stop(config, shared).await?,
                ArmCommand::EmergencyStop => {}
                ArmCommand::ClearFaults => {
                    carry.estop_pending = false;
                    self.send(FunctionUid::CLEAR_FAULTS, Vec::new()).await?;
                }
            }
        }
        if shutdown {
            return Ok(true);
        }
        Ok(false)
    }

    fn set_twist(&mut self, t: Twist, shared: &SharedRef) {
        self.twist = t;
        lock(shared).twist = t;
    }

    async fn motion(
        &mut self,
        t: Twist,
        config: &KortexConfig,
        shared: &SharedRef,
    ) -> Result<(), LinkError> {
        let finite = t.is_finite();
        if !finite {
            // The safety layer refuses these already; here they can only mean "stop".
            return self.stop(config, shared).await;
        }
        self.send(FunctionUid::SEND_TWIST_COMMAND, twist_command(&t))
            .await?;
        // The gripper keeps its speed until told otherwise, so it is sent only on change.
        let g = t.gripper.clamp(-1.0, 1.0);
        if g != self.gripper_sent {
            self.gripper_speed(g, config).await?;
        }
        self.last_motion_command = Instant::now();
        self.set_twist(t, shared);
        Ok(())
    }

    async fn gripper_speed(&mut self, g: f64, config: &KortexConfig) -> Result<(), LinkError> {
        let speed = payload::gripper_speed(g, config.gripper_finger);
        self.send(FunctionUid::SEND_GRIPPER_COMMAND, speed).await?;
        self.gripper_sent = g;
        Ok(())
    }

    async fn stop(&mut self, config: &KortexConfig, shared: &SharedRef) -> Result<(), LinkError> {
        self.send(FunctionUid::STOP, Vec::new()).await?;
        if self.gripper_sent != 0.0 {
            self.gripper_speed(0.0, config).await?;
        }
        self.set_twist(Twist::ZERO, shared);
        Ok(())
    }

    /// Handles one frame from the arm.
    fn received(&mut self, f: Frame, shared: &SharedRef) -> Result<bool, LinkError> {
        if f.header.frame_type != FrameType::Response {
            self.skipped.skip(&f, "");
            return Ok(false);
        }
        let Some((function, _)) = self.pending.remove(&f.header.message_id) else {
            self.skipped.skip(
                &f,
                " answering a request lams did not send (or no longer awaits)",
            );
            return Ok(false);
        };
        match read_answer(function, &f)? {
            Answer::Refused(r) => {
                if SESSION_GONE.contains(&r.sub) {
                    return Err(LinkError::SessionLost(r.text));
                }
                if !(function == FunctionUid::STOP && r.sub == ROBOT_NOT_MOVING) {
                    let text = if r.sub == NOT_IN_CONTROL {
                        NOT_IN_CONTROL_TEXT.to_string()
                    } else {
                        r.text
                    };
                    if lock(shared).note(text.clone()) {
                        tracing::warn!("{text}");
                    }
                }
            }
            Answer::Pose(pose) => {
                let mut s = lock(shared);
                s.pose = Some(pose);
                s.measured_at = Some(std::time::Instant::now());
            }
            Answer::Gripper(g) => lock(shared).gripper = g,
            Answer::Done if function == FunctionUid::APPLY_EMERGENCY_STOP => {
                lock(shared).fault("emergency stop".into())
            }
            Answer::Done => {}
        }
        Ok(false)
    }

    async fn on_tick(
        &mut self,
        config: &KortexConfig,
        command_timeout: Duration,
        shared: &SharedRef,
    ) -> Result<bool, LinkError> {
        let now = Instant::now();
        if let Some((function, at)) = self
            .pending
            .values()
            .find(|(f, at)| now.duration_since(*at) > rpc_timeout(config, *f))
        {
            return Err(LinkError::Overdue {
                function: *function,
                ms: now.duration_since(*at).as_millis(),
            });
        }
        // The caller's control loop went quiet while the arm moves: stop it here.
        if !self.twist.is_zero() && now.duration_since(self.last_motion_command) > command_timeout {
            tracing::warn!(
                "no motion command for {} ms: stopping the arm",
                command_timeout.as_millis()
            );
            self.send(FunctionUid::SEND_TWIST_COMMAND, zero_twist())
                .await?;
            self.send(FunctionUid::STOP, Vec::new()).await?;
            self.set_twist(Twist::ZERO, shared);
        }
        // One poll of each kind in flight at a time, so a slow arm is not flooded.
        let polling = |f: FunctionUid| self.pending.values().any(|(p, _)| *p == f);
        let need_pose = !polling(FunctionUid::GET_MEASURED_CARTESIAN_POSE);
        let need_gripper = !polling(FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT);
        if need_pose {
            self.send(FunctionUid::GET_MEASURED_CARTESIAN_POSE, Vec::new())
                .await?;
        }
        if need_gripper {
            self.send(
                FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT,
                gripper_request(),
            )
            .await?;
        }
        if now.duration_since(self.last_sent) > KEEP_ALIVE {
            self.send(FunctionUid::KEEP_ALIVE, Vec::new()).await?;
        }
        Ok(false)
    }

    /// Stops the arm and closes the session, waiting briefly for the answers.
    async fn close(&mut self) {
        let _ = self.send(FunctionUid::STOP, Vec::new()).await;
        if let Ok(id) = self.send(FunctionUid::CLOSE_SESSION, Vec::new()).await {
            let until = Instant::now() + CLOSE_WAIT;
            loop {
                match tokio::time::timeout_at(until, self.frames.recv()).await {
                    Ok(Some(Ok(f))) if f.header.message_id == id => break,
                    Ok(Some(Ok(_))) => {}
                    _ => break,
                }
            }
        }
        let _ = self.writer.shutdown().await;
    }
}
