//! The client task: one connection at a time to the arm, with login, single-level servoing,
//! pipelined RPCs, pose and gripper polling, the caller-silence backstop, and reconnects with
//! backoff. It runs on the `KortexArm`'s own thread and talks to it through `Shared` and a
//! command channel.

use super::frame::{self, Frame, FrameError, FrameType, FunctionUid, Header, MAX_FRAME_LEN};
use super::messages::{
    self, CartesianReferenceFrame, CreateSessionInfo, Finger, Gripper, GripperCommand, GripperMode,
    GripperRequest, ServoingMode, ServoingModeInformation, TwistCommand,
};
use super::{KortexConfig, LinkState, SharedRef, ToClient, lock};
use crate::arm::ArmCommand;
use crate::core::{Pose, Twist};
use prost::Message;
use std::collections::HashMap;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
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

/// Why a connection ended.
enum End {
    Shutdown,
    Lost(String),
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
                let mut s = lock(&shared);
                s.link = LinkState::Down(reason);
                s.twist = Twist::ZERO;
            }
        }
        // Wait before the next attempt, still listening: an e-stop is remembered, motion is
        // dropped (the caller was told the link is down), shutdown ends at once.
        let until = Instant::now() + backoff;
        loop {
            tokio::select! {
                _ = tokio::time::sleep_until(until) => break,
                msg = rx.recv() => match msg {
                    None | Some(ToClient::Shutdown) => return,
                    Some(ToClient::Command { command, .. }) => note_while_down(command, &mut carry),
                },
            }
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

/// An RPC failure during login, with its sub-error code.
struct Refusal {
    sub: u32,
    text: String,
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
}

impl Drop for Conn {
    fn drop(&mut self) {
        self.reader.abort();
    }
}

impl Conn {
    /// Connects, logs in, sets single-level servoing, stops the arm, applies a pending e-stop,
    /// and measures a first pose; then marks the link up.
    async fn open(
        config: &KortexConfig,
        shared: &SharedRef,
        carry: &mut Carry,
    ) -> Result<Conn, String> {
        let address = config.address();
        let connect = timeout(
            Duration::from_millis(config.connect_timeout_ms),
            TcpStream::connect((config.ip.as_str(), config.port)),
        )
        .await;
        let stream = match connect {
            Err(_) => {
                return Err(format!(
                    "no answer from {address} within {} ms",
                    config.connect_timeout_ms
                ));
            }
            Ok(Err(e)) => return Err(format!("cannot connect to {address}: {e}")),
            Ok(Ok(s)) => s,
        };
        // Twists are tiny and time-critical: no Nagle delay.
        let _ = stream.set_nodelay(true);
        let (mut read_half, writer) = stream.into_split();
        let (ftx, frames) = mpsc::channel(64);
        let reader = tokio::spawn(async move {
            loop {
                let result = frame::read_frame(&mut read_half, MAX_FRAME_LEN).await;
                let last = !matches!(result, Ok(Some(_)));
                let item = match result {
                    Ok(Some(f)) => Ok(f),
                    Ok(None) => Err(FrameError::Io("the arm closed the connection".into())),
                    Err(e) => Err(e),
                };
                if ftx.send(item).await.is_err() || last {
                    break;
                }
            }
        });
        let now = Instant::now();
        let mut conn = Conn {
            writer,
            frames,
            reader,
            session_id: 0,
            next_id: 0,
            pending: HashMap::new(),
            last_sent: now,
            epoch: 0,
            twist: Twist::ZERO,
            gripper_sent: 0.0,
            last_motion_command: now,
        };
        let rpc = Duration::from_millis(config.rpc_timeout_ms);
        let ms = config.inactivity_timeout_ms as u32;
        let login = CreateSessionInfo {
            username: config.username.clone(),
            session_inactivity_timeout: ms,
            password: config.password.expose().to_string(),
            connection_inactivity_timeout: ms,
        };
        let reply = conn
            .call(FunctionUid::CREATE_SESSION, login.encode_to_vec(), rpc)
            .await?;
        let reply = reply.map_err(|r| match r.sub {
            15 | 16 => format!(
                "login refused for user '{}': wrong user name or password",
                messages::sanitize(&config.username, 40)
            ),
            _ => r.text,
        })?;
        // The arm assigns the session id in its response; every later request carries it.
        conn.session_id = reply.header.session_id;

        let servo = ServoingModeInformation {
            servoing_mode: ServoingMode::SingleLevel as i32,
        };
        if let Err(r) = conn
            .call(FunctionUid::SET_SERVOING_MODE, servo.encode_to_vec(), rpc)
            .await?
        {
            // Twists are ignored outside single-level servoing: the user must see why.
            lock(shared).fault(r.text);
        }
        // Whatever the arm was doing before this connection, it stops now.
        if let Err(r) = conn.call(FunctionUid::STOP, Vec::new(), rpc).await?
            && r.sub != ROBOT_NOT_MOVING
        {
            lock(shared).fault(r.text);
        }
        if carry.estop_pending {
            match conn
                .call(FunctionUid::APPLY_EMERGENCY_STOP, Vec::new(), rpc)
                .await?
            {
                Ok(_) => {
                    carry.estop_pending = false;
                    lock(shared).fault("emergency stop".into());
                }
                Err(r) => lock(shared).fault(r.text),
            }
        }
        let pose_frame = conn
            .call(FunctionUid::GET_MEASURED_CARTESIAN_POSE, Vec::new(), rpc)
            .await?
            .map_err(|r| r.text)?;
        let pose = decode_pose(&pose_frame.payload)?;
        let gripper = conn
            .call(
                FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT,
                gripper_request(),
                rpc,
            )
            .await?;
        let mut s = lock(shared);
        match gripper {
            Ok(f) => s.gripper = decode_gripper(&f.payload)?,
            Err(r) => s.fault(r.text),
        }
        s.pose = Some(pose);
        s.measured_at = Some(std::time::Instant::now());
        s.twist = Twist::ZERO;
        s.epoch += 1;
        s.link = LinkState::Up;
        conn.epoch = s.epoch;
        tracing::info!("arm link up: {address}, session {}", conn.session_id);
        Ok(conn)
    }

    /// Sends a request; returns its message id.
    async fn send(&mut self, function: FunctionUid, payload: Vec<u8>) -> Result<u16, String> {
        // Message ids wrap within their 16 bits; 0 is skipped so that it never names a request.
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let id = self.next_id;
        let f = Frame::new(Header::request(function, self.session_id, id), payload);
        let bytes = f
            .encode()
            .map_err(|e| format!("cannot encode {function}: {e}"))?;
        match timeout(WRITE_TIMEOUT, self.writer.write_all(&bytes)).await {
            Err(_) => return Err("the arm stopped reading (write timed out)".into()),
            Ok(Err(e)) => return Err(format!("cannot send to the arm: {e}")),
            Ok(Ok(())) => {}
        }
        let now = Instant::now();
        self.pending.insert(id, (function, now));
        self.last_sent = now;
        Ok(id)
    }

    /// One request and its response, during login. The outer error ends the connection; the
    /// inner is the arm's refusal.
    async fn call(
        &mut self,
        function: FunctionUid,
        payload: Vec<u8>,
        within: Duration,
    ) -> Result<Result<Frame, Refusal>, String> {
        let id = self.send(function, payload).await?;
        let deadline = Instant::now() + within;
        loop {
            let next = tokio::time::timeout_at(deadline, self.frames.recv()).await;
            let frame = match next {
                Err(_) => {
                    return Err(format!(
                        "no answer to {function} within {} ms",
                        within.as_millis()
                    ));
                }
                Ok(None) => return Err("the arm closed the connection".into()),
                Ok(Some(Err(e))) => return Err(format!("bad frame from the arm: {e}")),
                Ok(Some(Ok(f))) => f,
            };
            match frame.header.frame_type {
                FrameType::Response if frame.header.message_id == id => {
                    self.pending.remove(&id);
                    return Ok(refusal(function, &frame).map_or(Ok(frame), Err));
                }
                FrameType::Response => {
                    return Err(format!(
                        "the arm answered a request lams did not send (message id {})",
                        frame.header.message_id
                    ));
                }
                // Notifications are not subscribed to; anything else is not for a client.
                FrameType::Notification => {}
                other => return Err(format!("unexpected {other:?} frame from the arm")),
            }
        }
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
        let rpc_timeout = Duration::from_millis(config.rpc_timeout_ms);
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
                    None => Err("the arm closed the connection".into()),
                    Some(Err(e)) => Err(format!("bad frame from the arm: {e}")),
                    Some(Ok(f)) => self.received(f, shared),
                },
                _ = tick.tick() => self.on_tick(rpc_timeout, command_timeout, shared).await,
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
    ) -> Result<bool, String> {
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
    ) -> Result<(), String> {
        let finite = t.is_finite();
        if !finite {
            // The safety layer refuses these already; here they can only mean "stop".
            return self.stop(config, shared).await;
        }
        let cmd = TwistCommand {
            reference_frame: CartesianReferenceFrame::Mixed as i32,
            twist: Some(messages::Twist {
                linear_x: t.linear.x as f32,
                linear_y: t.linear.y as f32,
                linear_z: t.linear.z as f32,
                angular_x: t.angular.x as f32,
                angular_y: t.angular.y as f32,
                angular_z: t.angular.z as f32,
            }),
            duration: 0,
        };
        self.send(FunctionUid::SEND_TWIST_COMMAND, cmd.encode_to_vec())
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

    async fn gripper_speed(&mut self, g: f64, config: &KortexConfig) -> Result<(), String> {
        let cmd = GripperCommand {
            mode: GripperMode::Speed as i32,
            gripper: Some(Gripper {
                finger: vec![Finger {
                    finger_identifier: config.gripper_finger,
                    value: g as f32,
                }],
            }),
            duration: 0,
        };
        self.send(FunctionUid::SEND_GRIPPER_COMMAND, cmd.encode_to_vec())
            .await?;
        self.gripper_sent = g;
        Ok(())
    }

    async fn stop(&mut self, config: &KortexConfig, shared: &SharedRef) -> Result<(), String> {
        self.send(FunctionUid::STOP, Vec::new()).await?;
        if self.gripper_sent != 0.0 {
            self.gripper_speed(0.0, config).await?;
        }
        self.set_twist(Twist::ZERO, shared);
        Ok(())
    }

    /// Handles one frame from the arm.
    fn received(&mut self, f: Frame, shared: &SharedRef) -> Result<bool, String> {
        match f.header.frame_type {
            FrameType::Response => {}
            FrameType::Notification => return Ok(false),
            other => return Err(format!("unexpected {other:?} frame from the arm")),
        }
        let Some((function, _)) = self.pending.remove(&f.header.message_id) else {
            return Err(format!(
                "the arm answered a request lams did not send (message id {})",
                f.header.message_id
            ));
        };
        if let Some(r) = refusal(function, &f) {
            if !(function == FunctionUid::STOP && r.sub == ROBOT_NOT_MOVING) {
                let text = r.text.clone();
                if lock(shared).note_fault(r.text) {
                    tracing::warn!("{text}");
                }
            }
            return Ok(false);
        }
        match function {
            FunctionUid::GET_MEASURED_CARTESIAN_POSE => {
                let pose = decode_pose(&f.payload)?;
                let mut s = lock(shared);
                s.pose = Some(pose);
                s.measured_at = Some(std::time::Instant::now());
            }
            FunctionUid::GET_MEASURED_GRIPPER_MOVEMENT => {
                let g = decode_gripper(&f.payload)?;
                lock(shared).gripper = g;
            }
            FunctionUid::APPLY_EMERGENCY_STOP => lock(shared).fault("emergency stop".into()),
            _ => {}
        }
        Ok(false)
    }

    async fn on_tick(
        &mut self,
        rpc_timeout: Duration,
        command_timeout: Duration,
        shared: &SharedRef,
    ) -> Result<bool, String> {
        let now = Instant::now();
        if let Some((function, at)) = self
            .pending
            .values()
            .find(|(_, at)| now.duration_since(*at) > rpc_timeout)
        {
            return Err(format!(
                "no answer to {function} for {} ms",
                now.duration_since(*at).as_millis()
            ));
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

fn zero_twist() -> Vec<u8> {
    TwistCommand {
        reference_frame: CartesianReferenceFrame::Mixed as i32,
        twist: Some(messages::Twist::default()),
        duration: 0,
    }
    .encode_to_vec()
}

fn gripper_request() -> Vec<u8> {
    GripperRequest {
        mode: GripperMode::Position as i32,
    }
    .encode_to_vec()
}

/// The arm's refusal in a response, if its header carries an error code.
fn refusal(function: FunctionUid, f: &Frame) -> Option<Refusal> {
    let code = u32::from(f.header.error_code);
    if code == 0 {
        return None;
    }
    let mut sub = u32::from(f.header.error_sub_code);
    if let Ok(e) = messages::Error::decode(f.payload.as_slice())
        && e.error_code != 0
    {
        sub = e.error_sub_code;
    }
    Some(Refusal {
        sub,
        text: messages::describe_error(
            &function.to_string(),
            code,
            u32::from(f.header.error_sub_code),
            &f.payload,
        ),
    })
}

fn decode_pose(payload: &[u8]) -> Result<Pose, String> {
    let p = messages::Pose::decode(payload)
        .map_err(|e| format!("the arm's pose does not decode: {e}"))?;
    let k = [
        f64::from(p.x) * 100.0,
        f64::from(p.y) * 100.0,
        f64::from(p.z) * 100.0,
        f64::from(p.theta_x),
        f64::from(p.theta_y),
        f64::from(p.theta_z),
    ];
    if k.iter().any(|v| !v.is_finite()) {
        return Err("the arm reported a pose with a non-finite number".into());
    }
    Ok(Pose::from_kinova(k))
}

fn decode_gripper(payload: &[u8]) -> Result<f64, String> {
    let g = Gripper::decode(payload)
        .map_err(|e| format!("the arm's gripper reading does not decode: {e}"))?;
    match g.finger.first() {
        Some(f) if f.value.is_finite() => Ok(f64::from(f.value).clamp(0.0, 1.0)),
        Some(_) => Err("the arm reported a non-finite gripper position".into()),
        // An arm without a gripper: report it fully open.
        None => Ok(0.0),
    }
}
