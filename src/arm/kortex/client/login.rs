//! Opening a connection: connect, log in, set single-level servoing, stop the arm, apply an
//! e-stop asked for while the link was down, and take a first measurement. Each request
//! waits for its answer here; once the link is up, requests are pipelined (`Conn::serve`).

use super::payload::{decode_gripper, decode_pose, gripper_request};
use super::{
    Carry, Conn, KEEP_ALIVE, LinkError, ROBOT_NOT_MOVING, SESSION_GONE, Skipped, rpc_timeout,
};
use crate::arm::kortex::frame::{self, Frame, FrameError, FrameType, FunctionUid, MAX_FRAME_LEN};
use crate::arm::kortex::messages::{
    self, CreateSessionInfo, ServoingMode, ServoingModeInformation,
};
use crate::arm::kortex::{KortexConfig, LinkState, SharedRef, lock};
use crate::core::Twist;
use prost::Message;
use std::collections::HashMap;
use std::time::Duration;
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::time::{Instant, timeout};

/// The arm's refusal of one request, with its sub-error code.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The sub-error code (`Errors.proto`): the error payload's when it names one, else the
    /// header's.
    pub sub: u32,
    /// The refusal as the user reads it.
    pub text: String,
}

/// Sub-errors of CreateSession that mean a wrong user name or password.
const BAD_CREDENTIALS: [u32; 2] = [15, 16];

impl Conn {
    /// Connects, logs in, sets single-level servoing, stops the arm, applies a pending e-stop,
    /// and measures a first pose; then marks the link up.
    pub(super) async fn open(
        config: &KortexConfig,
        shared: &SharedRef,
        carry: &mut Carry,
    ) -> Result<Conn, LinkError> {
        let mut conn = Conn::start(connect(config).await?);
        // Everything at login may take the long timeout: an arm busy starting up is not a
        // lost link, and nothing moves until login has finished.
        let rpc = rpc_timeout(config, FunctionUid::CREATE_SESSION);
        conn.log_in(config, rpc).await?;
        conn.prepare(shared, carry, rpc).await?;
        conn.measure_first(shared, rpc).await?;
        tracing::info!(
            "arm link up: {}, session {}",
            config.address(),
            conn.session_id
        );
        Ok(conn)
    }

    /// A connection over `stream`, with a task reading its frames.
    fn start(stream: TcpStream) -> Conn {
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
        Conn {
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
            skipped: Skipped::default(),
        }
    }

    /// Creates the session; the arm's answer carries the session id every later request
    /// carries.
    async fn log_in(&mut self, config: &KortexConfig, rpc: Duration) -> Result<(), LinkError> {
        let login = CreateSessionInfo {
            username: config.username.clone(),
            session_inactivity_timeout: config.session_timeout_ms as u32,
            password: config.password.expose().to_string(),
            connection_inactivity_timeout: config.connection_timeout_ms as u32,
        };
        let reply = self
            .call(FunctionUid::CREATE_SESSION, login.encode_to_vec(), rpc)
            .await?;
        let reply = reply.map_err(|r| {
            if BAD_CREDENTIALS.contains(&r.sub) {
                LinkError::LoginRefused {
                    user: messages::sanitize(&config.username, 40),
                }
            } else {
                LinkError::Refused(r.text)
            }
        })?;
        self.session_id = reply.header.session_id;
        Ok(())
    }

    /// Single-level servoing, the arm stopped, and the e-stop asked for while the link was
    /// down applied; a refusal is shown as a fault, not the end of the connection.
    async fn prepare(
        &mut self,
        shared: &SharedRef,
        carry: &mut Carry,
        rpc: Duration,
    ) -> Result<(), LinkError> {
        let servo = ServoingModeInformation {
            servoing_mode: ServoingMode::SingleLevel as i32,
        };
        if let Err(r) = self
            .call(FunctionUid::SET_SERVOING_MODE, servo.encode_to_vec(), rpc)
            .await?
        {
            // Twists are ignored outside single-level servoing: the user must see why.
            lock(shared).fault(r.text);
        }
        // Whatever the arm was doing before this connection, it stops now.
        if let Err(r) = self.call(FunctionUid::STOP, Vec::new(), rpc).await?
            && r.sub != ROBOT_NOT_MOVING
        {
            lock(shared).fault(r.text);
        }
        if carry.estop_pending {
            match self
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
        Ok(())
    }

    /// The first pose and gripper measurement; with them the link is up (a new epoch).
    async fn measure_first(&mut self, shared: &SharedRef, rpc: Duration) -> Result<(), LinkError> {
        let pose_frame = self
            .call(FunctionUid::GET_MEASURED_CARTESIAN_POSE, Vec::new(), rpc)
            .await?
            .map_err(|r| LinkError::Refused(r.text))?;
        let pose = decode_pose(&pose_frame.payload)?;
        let gripper = self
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
        self.epoch = s.epoch;
        Ok(())
    }

    /// One request and its response, during login. The outer error ends the connection; the
    /// inner is the arm's refusal.
    async fn call(
        &mut self,
        function: FunctionUid,
        payload: Vec<u8>,
        within: Duration,
    ) -> Result<Result<Frame, Refusal>, LinkError> {
        let id = self.send(function, payload).await?;
        let deadline = Instant::now() + within;
        loop {
            // A slow answer must not let the connection's inactivity timeout run out: keep
            // the link alive meanwhile, as the live link does.
            let wake = (self.last_sent + KEEP_ALIVE).min(deadline);
            let next = tokio::time::timeout_at(wake, self.frames.recv()).await;
            let frame = match next {
                Err(_) if wake < deadline => {
                    self.send(FunctionUid::KEEP_ALIVE, Vec::new()).await?;
                    continue;
                }
                Err(_) => {
                    return Err(LinkError::NoAnswer {
                        function,
                        ms: within.as_millis(),
                    });
                }
                Ok(None) => return Err(LinkError::Closed),
                Ok(Some(Err(e))) => return Err(LinkError::BadFrame(e)),
                Ok(Some(Ok(f))) => f,
            };
            if frame.header.frame_type != FrameType::Response {
                self.skipped.skip(&frame, "");
                continue;
            }
            // The answer to a KeepAlive sent while waiting.
            if frame.header.message_id != id
                && self.pending.remove(&frame.header.message_id).is_some()
            {
                continue;
            }
            if frame.header.message_id != id {
                self.skipped.skip(
                    &frame,
                    " answering a request lams did not send (or no longer awaits)",
                );
                continue;
            }
            self.pending.remove(&id);
            return match refusal(function, &frame) {
                None => Ok(Ok(frame)),
                Some(r)
                    if SESSION_GONE.contains(&r.sub) && function != FunctionUid::CREATE_SESSION =>
                {
                    Err(LinkError::SessionLost(r.text))
                }
                Some(r) => Ok(Err(r)),
            };
        }
    }
}

/// The arm's refusal in a response, if its header carries an error code.
pub(super) fn refusal(function: FunctionUid, f: &Frame) -> Option<Refusal> {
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

/// The TCP connection to the arm, within the connect timeout.
async fn connect(config: &KortexConfig) -> Result<TcpStream, LinkError> {
    let address = config.address();
    let connect = timeout(
        Duration::from_millis(config.connect_timeout_ms),
        TcpStream::connect((config.ip.as_str(), config.port)),
    )
    .await;
    match connect {
        Err(_) => Err(LinkError::ConnectTimeout {
            address,
            ms: config.connect_timeout_ms,
        }),
        Ok(Err(source)) => Err(LinkError::Connect { address, source }),
        Ok(Ok(s)) => Ok(s),
    }
}
