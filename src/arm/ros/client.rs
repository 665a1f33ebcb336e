//! The client task: one WebSocket at a time to rosbridge, set up (advertise, subscribe, the
//! interface's calls, a zero twist first), then commands out and feedback in, with the
//! caller-silence backstop, the pose-staleness check, and reconnects with backoff. It runs on
//! the `RosArm`'s own thread and talks to it through `Shared` and a command channel.
//!
//! Three things rosbridge does shape it (rosbridge_server's `websocket_handler.py`,
//! rosbridge_library's `capabilities/call_service.py` and `internal/services.py`):
//! - It handles one client's messages in order, one at a time, and answers a `call_service`
//!   only once it has handled it; so the answer to a call sent after a zero twist proves that
//!   the zero twist was published. Every stop is followed by such a call (the controller's
//!   own stop service, or a confirming call), and at exit the connection is kept until it is
//!   answered, at most `stop_confirm_ms`: rosbridge drops what it has not yet handled of a
//!   client that disconnects.
//! - A call to a service its node has not discovered yet is answered at once with
//!   `result: false` and "Service … does not exist"; the connect calls are made again with
//!   backoff until they succeed, and the link is not up (motion is refused) until then.
//! - Nothing is acknowledged but calls: a publish is never answered.

use super::config::{
    GripperCommandKind, GripperFeedbackKind, Interface, ObjectSource, PoseSource, RosConfig,
    ServiceCall, TF_STATIC_TOPIC, TF_TOPIC,
};
use super::frames::{TfTree, frame_name};
use super::protocol::{self, Incoming, MessageError};
use super::{LinkState, SharedRef, ToClient, lock};
use crate::arm::ArmCommand;
use crate::arm::link::{mark_down, wait_out};
use crate::core::{Pose, Twist};
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::collections::HashMap;
use std::time::{Duration, SystemTime};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior, interval, timeout};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream, connect_async};

type Socket = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// How long each part of the goodbye (the stop's messages, the close) may take at exit.
const CLOSE_WAIT: Duration = Duration::from_millis(300);
/// How often the client checks the pose's age, the caller's silence, calls to retry and the
/// stop's confirmation (and the keep-alive's rate, when faster).
const CHECK_PERIOD: Duration = Duration::from_millis(20);
/// The beginning of the fault an unconfirmed stop shows; cleared when the answer comes.
const UNCONFIRMED: &str = "stop not confirmed";
/// The beginning of the fault a message of the wrong shape shows; cleared by a good one.
const UNREADABLE: &str = "unreadable message";
/// What an unconfirmed stop's report gains when the link is lost before the answer came.
const LOST_AFTER: &str = "; then the link was lost";

/// Why the link went down; shown to the user as the link's state.
#[derive(Debug, thiserror::Error)]
enum LinkError {
    #[error("no WebSocket from {url} within {ms} ms")]
    ConnectTimeout { url: String, ms: u64 },
    #[error("cannot connect to rosbridge at {url}: {error}")]
    Connect { url: String, error: String },
    #[error("rosbridge stopped reading (a message waited {0} ms)")]
    WriteTimeout(u64),
    #[error("cannot send to rosbridge: {0}")]
    Send(String),
    #[error("rosbridge closed the connection")]
    Closed,
    #[error("the WebSocket failed: {0}")]
    Socket(String),
    #[error("rosbridge sent a message that is {0}")]
    Garbage(MessageError),
    #[error("no pose on {topic} for {ms} ms{why}")]
    Stale {
        topic: String,
        ms: u128,
        why: String,
    },
}

/// Why a connection ended.
enum End {
    Shutdown,
    Lost(LinkError),
}

pub(super) async fn run(
    config: RosConfig,
    iface: Interface,
    window: Duration,
    mut rx: mpsc::UnboundedReceiver<ToClient>,
    shared: SharedRef,
) {
    let min = Duration::from_millis(config.reconnect_min_ms);
    let max = Duration::from_millis(config.reconnect_max_ms);
    let window_end = Instant::now() + window;
    let mut backoff = min;
    loop {
        {
            let mut s = lock(&shared);
            s.attempts += 1;
            s.attempt_started = Some(std::time::Instant::now());
            s.attempt_open = true;
        }
        let end = match Conn::open(&config, &iface, &shared).await {
            Ok(conn) => {
                backoff = min;
                conn.serve(&config, &mut rx, &shared).await
            }
            Err(reason) => End::Lost(reason),
        };
        match end {
            End::Shutdown => return,
            End::Lost(reason) => {
                tracing::warn!("rosbridge link down: {reason}");
                mark_down(&shared, reason.to_string());
                let mut s = lock(&shared);
                s.attempt_open = false;
                if let Some(why) = &s.unconfirmed_stop
                    && !why.ends_with(LOST_AFTER)
                {
                    s.unconfirmed_stop = Some(format!("{why}{LOST_AFTER}"));
                }
            }
        }
        // Inside the start-up window the next attempt never falls past its end: a bridge that
        // comes up late in the window is found by the attempt made at its end.
        let now = Instant::now();
        let wait = if now < window_end {
            backoff.min(window_end - now)
        } else {
            backoff
        };
        // An e-stop is in `Shared` already; motion is dropped.
        if !wait_out(&mut rx, wait, |_| {}).await {
            let mut s = lock(&shared);
            // (A link that never came up had no arm to stop.)
            if let (LinkState::Down(why), true) = (&s.link, s.epoch > 0) {
                s.unconfirmed_stop = Some(format!(
                    "no stop could be sent at exit: the link to rosbridge is down ({why})"
                ));
            }
            return;
        }
        backoff = (backoff * 2).min(max);
    }
}

/// A connect call and where it stands.
struct Required {
    call: ServiceCall,
    /// The id of the try awaiting its answer.
    pending: Option<String>,
    done: bool,
    /// Why the last try failed, and when to try again.
    failed: Option<String>,
    retry_at: Option<Instant>,
    backoff: Duration,
}

/// The call sent after the latest stop, awaiting the answer that confirms it.
struct Probe {
    id: String,
    sent: Instant,
    /// Reported as unconfirmed (its timeout passed).
    late: bool,
}

/// One live connection.
struct Conn<'a> {
    ws: Socket,
    iface: &'a Interface,
    write_timeout: Duration,
    epoch: u64,
    tf: TfTree,
    opened: Instant,
    pose: Option<Pose>,
    measured: Option<Instant>,
    gripper: f64,
    /// Why the latest message on a subscribed topic gave no pose, for the staleness report.
    last_error: Option<String>,
    /// The twist in force as lams last published it, and when the caller issued it (the
    /// stamp it carries every time it is published again).
    twist: Twist,
    issued: SystemTime,
    last_motion: Instant,
    gripper_sent: f64,
    next_id: u64,
    /// Calls and goals awaiting their answer: id → what was called. (An answer that never
    /// comes leaves one short entry per gripper change on this connection.)
    calls: HashMap<String, String>,
    url: String,
    /// The connect calls: the link is up only once each has succeeded.
    required: Vec<Required>,
    retry_max: Duration,
    probe: Option<Probe>,
    confirm_timeout: Duration,
    /// The keep-alive's period, if the interface asks for one, and when a twist last went out.
    keepalive: Option<Duration>,
    published: Instant,
    /// The live objects (`[ros.objects]`), by name.
    objects: Vec<(String, ObjectSource)>,
}

fn empty_type(ros: u8) -> &'static str {
    if ros == 1 {
        "std_msgs/Empty"
    } else {
        "std_msgs/msg/Empty"
    }
}

fn tf_type(ros: u8) -> &'static str {
    if ros == 1 {
        "tf2_msgs/TFMessage"
    } else {
        "tf2_msgs/msg/TFMessage"
    }
}

fn pose_type(ros: u8) -> &'static str {
    if ros == 1 {
        "geometry_msgs/PoseStamped"
    } else {
        "geometry_msgs/msg/PoseStamped"
    }
}

fn joint_state_type(ros: u8) -> &'static str {
    if ros == 1 {
        "sensor_msgs/JointState"
    } else {
        "sensor_msgs/msg/JointState"
    }
}

impl<'a> Conn<'a> {
    async fn open(
        config: &RosConfig,
        iface: &'a Interface,
        shared: &SharedRef,
    ) -> Result<Conn<'a>, LinkError> {
        let ms = config.connect_timeout_ms;
        let ws = match timeout(
            Duration::from_millis(ms),
            connect_async(config.url.as_str()),
        )
        .await
        {
            Err(_) => {
                return Err(LinkError::ConnectTimeout {
                    url: config.url.clone(),
                    ms,
                });
            }
            Ok(Err(e)) => {
                return Err(LinkError::Connect {
                    url: config.url.clone(),
                    error: e.to_string(),
                });
            }
            Ok(Ok((ws, _))) => ws,
        };
        let epoch = {
            let mut s = lock(shared);
            s.epoch += 1;
            s.link = LinkState::Down(format!(
                "rosbridge at {} answered; waiting for the pose on {}",
                config.url, iface.pose.topic
            ));
            s.epoch
        };
        let retry_min = Duration::from_millis(config.reconnect_min_ms);
        let now = Instant::now();
        let mut conn = Conn {
            ws,
            iface,
            write_timeout: Duration::from_millis(config.write_timeout_ms),
            epoch,
            tf: TfTree::default(),
            opened: now,
            pose: None,
            measured: None,
            gripper: 0.0,
            last_error: None,
            twist: Twist::ZERO,
            issued: SystemTime::now(),
            last_motion: now,
            gripper_sent: 0.0,
            next_id: 0,
            calls: HashMap::new(),
            url: config.url.clone(),
            required: iface
                .services
                .on_connect
                .iter()
                .map(|call| Required {
                    call: call.clone(),
                    pending: None,
                    done: false,
                    failed: None,
                    retry_at: None,
                    backoff: retry_min,
                })
                .collect(),
            retry_max: Duration::from_millis(config.reconnect_max_ms),
            probe: None,
            confirm_timeout: Duration::from_millis(config.stop_confirm_ms),
            keepalive: (iface.twist.keepalive_hz > 0.0)
                .then(|| Duration::from_secs_f64(1.0 / iface.twist.keepalive_hz)),
            published: now,
            objects: config
                .objects
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        };
        conn.set_up(shared).await?;
        Ok(conn)
    }

    /// Advertise, subscribe, the interface's calls, then Stop: in that order, so that the
    /// first thing published on the twist topic is a zero twist.
    async fn set_up(&mut self, shared: &SharedRef) -> Result<(), LinkError> {
        let i = self.iface;
        let mut ops = vec![protocol::advertise(&i.twist.topic, &i.twist.message_type)];
        let s = &i.services;
        for topic in [&s.stop_topic, &s.estop_topic, &s.clear_faults_topic] {
            if !topic.is_empty() {
                ops.push(protocol::advertise(topic, empty_type(i.ros)));
            }
        }
        ops.push(protocol::subscribe(&i.pose.topic, &i.pose_type()));
        if i.pose.source == PoseSource::Tf && !i.pose.static_topic.is_empty() {
            ops.push(protocol::subscribe(&i.pose.static_topic, &i.pose_type()));
        }
        if i.gripper.feedback == GripperFeedbackKind::JointState {
            ops.push(protocol::subscribe(
                &i.gripper.feedback_topic,
                joint_state_type(i.ros),
            ));
        }
        // The live objects: TF (both topics, unless the arm's pose already reads them) and
        // each PoseStamped topic once. Every connection subscribes afresh, so a restarted
        // bridge hears them again.
        let mut topics: Vec<(String, &str)> = Vec::new();
        for (_, source) in &self.objects {
            match source {
                ObjectSource::Frame(_) => {
                    for t in [TF_TOPIC, TF_STATIC_TOPIC] {
                        topics.push((t.to_string(), tf_type(i.ros)));
                    }
                }
                ObjectSource::Topic { topic } => topics.push((topic.clone(), pose_type(i.ros))),
            }
        }
        topics.sort();
        topics.dedup();
        for (topic, ty) in topics {
            let arm_reads = topic == i.pose.topic
                || (i.pose.source == PoseSource::Tf && topic == i.pose.static_topic);
            if !arm_reads {
                ops.push(protocol::subscribe(&topic, ty));
            }
        }
        for op in ops {
            self.write(&op).await?;
        }
        for r in 0..self.required.len() {
            self.try_required(r).await?;
        }
        // An e-stop pressed while the link was down (or before it came up) goes out first.
        if lock(shared).estop {
            self.estop().await?;
        } else {
            self.stop().await?;
        }
        self.show_link(shared);
        Ok(())
    }

    /// Sends connect call `r` (again).
    async fn try_required(&mut self, r: usize) -> Result<(), LinkError> {
        let call = self.required[r].call.clone();
        let id = self.call_id(&call.service);
        self.required[r].pending = Some(id.clone());
        self.required[r].retry_at = None;
        self.write(&protocol::call_service(&id, &call)).await
    }

    /// The link's state as this connection sees it: up once a pose is measured and every
    /// connect call has succeeded; otherwise what it waits for, in words.
    fn show_link(&self, shared: &SharedRef) {
        let state = if let Some(r) = self.required.iter().find(|r| !r.done) {
            LinkState::Down(match &r.failed {
                Some(why) => format!("waiting for {} ({why}); lams keeps asking", r.call.service),
                None => format!("waiting for {} (no answer yet)", r.call.service),
            })
        } else if self.pose.is_none() {
            LinkState::Down(format!(
                "rosbridge at {} answered; waiting for the pose on {}",
                self.url, self.iface.pose.topic
            ))
        } else {
            LinkState::Up
        };
        let mut s = lock(shared);
        if s.link != state {
            match &state {
                LinkState::Up => tracing::info!("rosbridge link up at {}", self.url),
                LinkState::Down(why) => tracing::info!("rosbridge link not ready: {why}"),
            }
            if state == LinkState::Up {
                s.attempt_open = false;
            }
            s.link = state;
        }
    }

    fn call_id(&mut self, what: &str) -> String {
        self.next_id += 1;
        let id = format!("lams:{}", self.next_id);
        self.calls.insert(id.clone(), what.to_string());
        id
    }

    async fn write(&mut self, op: &Value) -> Result<(), LinkError> {
        let text = op.to_string();
        match timeout(self.write_timeout, self.ws.send(Message::text(text))).await {
            Err(_) => Err(LinkError::WriteTimeout(
                self.write_timeout.as_millis() as u64
            )),
            Ok(Err(e)) => Err(LinkError::Send(e.to_string())),
            Ok(Ok(())) => Ok(()),
        }
    }

    async fn publish_empty(&mut self, topic: &str) -> Result<(), LinkError> {
        if topic.is_empty() {
            return Ok(());
        }
        self.write(&protocol::publish(topic, serde_json::json!({})))
            .await
    }

    /// Publishes `t` measured from the latest pose (a zero twist needs none).
    async fn publish_twist(&mut self, t: Twist) -> Result<(), LinkError> {
        let pose = self.pose.unwrap_or(Pose(nalgebra::Isometry3::identity()));
        let msg = protocol::twist_message(self.iface, &t, &pose, self.issued);
        self.published = Instant::now();
        self.write(&protocol::publish(&self.iface.twist.topic, msg))
            .await
    }

    async fn gripper_speed(&mut self, g: f64) -> Result<(), LinkError> {
        let id = match self.iface.gripper.command {
            GripperCommandKind::None => {
                self.gripper_sent = g;
                return Ok(());
            }
            _ => self.call_id(&self.iface.gripper.name),
        };
        if let Some(op) = protocol::gripper_command(&self.iface.gripper, g, self.gripper, &id) {
            self.write(&op).await?;
        }
        self.gripper_sent = g;
        Ok(())
    }

    /// The stop's messages: a zero twist, the interface's Stop topic, a still gripper.
    async fn stop_messages(&mut self) -> Result<(), LinkError> {
        self.twist = Twist::ZERO;
        self.issued = SystemTime::now();
        self.publish_twist(Twist::ZERO).await?;
        let topic = self.iface.services.stop_topic.clone();
        self.publish_empty(&topic).await?;
        if self.gripper_sent != 0.0 {
            self.gripper_speed(0.0).await?;
        }
        Ok(())
    }

    /// The call after a stop (the controller's own stop, or the confirming call): its answer
    /// confirms that rosbridge handled everything sent before it.
    async fn confirm(&mut self) -> Result<(), LinkError> {
        let call = self.iface.stop_call();
        let id = self.call_id(&call.service);
        self.write(&protocol::call_service(&id, &call)).await?;
        // An answer to an earlier call confirms nothing sent after it.
        if let Some(old) = self.probe.replace(Probe {
            id,
            sent: Instant::now(),
            late: false,
        }) && old.late
        {
            // Still reported: the fault stays until an answer comes.
            self.probe.as_mut().expect("just set").late = true;
        }
        Ok(())
    }

    async fn stop(&mut self) -> Result<(), LinkError> {
        self.stop_messages().await?;
        self.confirm().await
    }

    async fn estop(&mut self) -> Result<(), LinkError> {
        self.stop_messages().await?;
        let topic = self.iface.services.estop_topic.clone();
        self.publish_empty(&topic).await?;
        self.confirm().await
    }

    /// The answer to the latest stop's call came: the stop is known to have arrived.
    fn confirmed(&mut self, shared: &SharedRef) {
        let Some(p) = self.probe.take() else { return };
        let mut s = lock(shared);
        s.unconfirmed_stop = None;
        if s.clear_faults_about(UNCONFIRMED) || p.late {
            tracing::info!(
                "rosbridge confirmed the stop after all ({} ms)",
                p.sent.elapsed().as_millis()
            );
        } else {
            tracing::debug!(
                "rosbridge confirmed the stop in {} ms",
                p.sent.elapsed().as_millis()
            );
        }
    }

    async fn serve(
        mut self,
        config: &RosConfig,
        rx: &mut mpsc::UnboundedReceiver<ToClient>,
        shared: &SharedRef,
    ) -> End {
        let period = self.keepalive.map_or(CHECK_PERIOD, |k| k.min(CHECK_PERIOD));
        let mut tick = interval(period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let command_timeout = Duration::from_millis(config.command_timeout_ms);
        let stale = Duration::from_millis(config.stale_ms);
        loop {
            let step = tokio::select! {
                // Commands first: an e-stop never waits behind feedback.
                biased;
                msg = rx.recv() => match msg {
                    None | Some(ToClient::Shutdown) => {
                        self.close(shared).await;
                        return End::Shutdown;
                    }
                    Some(first) => {
                        let mut batch = vec![first];
                        while let Ok(more) = rx.try_recv() {
                            batch.push(more);
                        }
                        self.commands(batch, shared).await
                    }
                },
                frame = self.ws.next() => match frame {
                    None => Err(LinkError::Closed),
                    Some(Err(e)) => Err(LinkError::Socket(e.to_string())),
                    Some(Ok(m)) => self.received(m, shared),
                },
                _ = tick.tick() => self.on_tick(command_timeout, stale, shared).await,
            };
            match step {
                Ok(true) => {
                    self.close(shared).await;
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
        shared: &SharedRef,
    ) -> Result<bool, LinkError> {
        let mut commands = Vec::with_capacity(batch.len());
        let mut shutdown = false;
        for msg in batch {
            match msg {
                ToClient::Shutdown => shutdown = true,
                ToClient::Command { epoch, command } => match command {
                    // Motion queued on an earlier connection is never published.
                    ArmCommand::Move(_) | ArmCommand::Stop if epoch != self.epoch => {}
                    c => commands.push(c),
                },
            }
        }
        // An e-stop goes out first; whatever was queued before it is moot.
        if let Some(last) = commands
            .iter()
            .rposition(|c| *c == ArmCommand::EmergencyStop)
        {
            self.estop().await?;
            set_twist(shared, Twist::ZERO);
            commands.drain(..=last);
        }
        for (i, c) in commands.iter().enumerate() {
            match c {
                ArmCommand::Move(t) => {
                    // Of several twists in a row only the newest matters.
                    if matches!(commands.get(i + 1), Some(ArmCommand::Move(_))) {
                        continue;
                    }
                    self.motion(*t, shared).await?;
                }
                ArmCommand::Stop => {
                    self.stop().await?;
                    set_twist(shared, Twist::ZERO);
                }
                ArmCommand::EmergencyStop => {}
                ArmCommand::ClearFaults => {
                    let topic = self.iface.services.clear_faults_topic.clone();
                    self.publish_empty(&topic).await?;
                }
            }
        }
        Ok(shutdown)
    }

    async fn motion(&mut self, t: Twist, shared: &SharedRef) -> Result<(), LinkError> {
        // The backend refuses motion under a latched e-stop already; a twist that slipped in
        // before the latch is dropped here.
        if !t.is_finite() || (lock(shared).estop && !t.is_zero()) {
            self.stop().await?;
            set_twist(shared, Twist::ZERO);
            return Ok(());
        }
        let was_moving = !self.twist.is_zero();
        self.twist = t;
        self.issued = SystemTime::now();
        self.last_motion = Instant::now();
        // Zero after zero says nothing new; every moving twist is published.
        if !t.is_zero() || was_moving {
            self.publish_twist(t).await?;
        }
        let g = t.gripper.clamp(-1.0, 1.0);
        if g != self.gripper_sent {
            self.gripper_speed(g).await?;
        }
        set_twist(shared, t);
        Ok(())
    }

    /// Handles one WebSocket message.
    fn received(&mut self, m: Message, shared: &SharedRef) -> Result<bool, LinkError> {
        let text = match m {
            Message::Text(t) => t,
            Message::Close(_) => return Err(LinkError::Closed),
            Message::Binary(_) => {
                note(
                    shared,
                    "rosbridge sent a binary message (lams asks for JSON); ignored",
                );
                return Ok(false);
            }
            _ => return Ok(false),
        };
        let op = match protocol::parse(text.as_str()) {
            Ok(op) => op,
            Err(e @ (MessageError::NotJson(_) | MessageError::NoOp)) => {
                return Err(LinkError::Garbage(e));
            }
            Err(e) => {
                note(shared, &format!("rosbridge: {e}"));
                return Ok(false);
            }
        };
        match op {
            Incoming::Publish { topic, msg } => self.feedback(&topic, &msg, shared),
            Incoming::Status { level, msg } => {
                if level == "error" || level == "warning" {
                    note(shared, &format!("rosbridge {level}: {msg}"));
                }
            }
            Incoming::ServiceResponse {
                id,
                service,
                result,
                values,
            } => {
                let what = self.calls.remove(&id).unwrap_or(service);
                let (ok, why) = protocol::service_outcome(result, &values);
                let refusal = format!("{what} refused");
                if self.probe.as_ref().is_some_and(|p| p.id == id) {
                    // Any answer confirms the order; a stop service that failed says so too.
                    self.confirmed(shared);
                }
                if let Some(r) = self
                    .required
                    .iter_mut()
                    .find(|r| r.pending.as_deref() == Some(id.as_str()))
                {
                    r.pending = None;
                    if ok {
                        r.done = true;
                        r.failed = None;
                        tracing::info!("{what} answered: {values}");
                    } else {
                        let again = r.backoff;
                        r.backoff = (r.backoff * 2).min(self.retry_max);
                        r.retry_at = Some(Instant::now() + again);
                        if r.failed.as_deref() != Some(why.as_str()) {
                            tracing::warn!(
                                "{what} failed ({why}); trying again every {} ms at most",
                                self.retry_max.as_millis()
                            );
                        }
                        r.failed = Some(why);
                    }
                    self.show_link(shared);
                } else if ok {
                    // What a failed call said is no longer true.
                    lock(shared).clear_faults_about(&refusal);
                } else {
                    note(shared, &format!("{refusal}: {why}"));
                }
            }
            Incoming::ActionResult { id, action, result } => {
                self.calls.remove(&id);
                if !result {
                    note(shared, &format!("{action}: the goal failed"));
                }
            }
            Incoming::Ignored(_) => {}
            Incoming::Unknown(op) => {
                note(
                    shared,
                    &format!("rosbridge sent an unknown op '{op}'; ignored"),
                );
            }
        }
        Ok(false)
    }

    fn feedback(&mut self, topic: &str, msg: &Value, shared: &SharedRef) {
        if !self.objects.is_empty() {
            self.objects_seen(topic, msg, shared);
        }
        let p = &self.iface.pose;
        let arm_topic = topic == p.topic || (!p.static_topic.is_empty() && topic == p.static_topic);
        let g = &self.iface.gripper;
        let gripper_topic =
            g.feedback == GripperFeedbackKind::JointState && topic == g.feedback_topic;
        if !self.objects.is_empty() && !arm_topic && !gripper_topic {
            // An object's topic alone: nothing of the arm in it.
            return;
        }
        match protocol::read(self.iface, &mut self.tf, topic, msg) {
            Ok(r) => {
                if let Some(g) = r.gripper {
                    self.gripper = g;
                    lock(shared).gripper = g;
                }
                if let Some(p) = r.pose {
                    let first = self.pose.is_none();
                    self.pose = Some(p);
                    let now = Instant::now();
                    self.measured = Some(now);
                    {
                        let mut s = lock(shared);
                        s.pose = Some(p);
                        s.measured_at = Some(now.into_std());
                        if self.last_error.take().is_some() {
                            // The pose reads again: the complaint about it is over.
                            s.clear_faults_about(UNREADABLE);
                        }
                    }
                    if first {
                        self.show_link(shared);
                    }
                }
            }
            Err(e) => {
                let text = e.to_string();
                note(shared, &format!("{UNREADABLE}: {text}"));
                self.last_error = Some(text);
            }
        }
    }

    /// The live objects a message on `topic` measured, into `Shared`. An object's TF frame
    /// counts as seen when the message carries its own transform (the frames above it may be
    /// static); its pose is the chain from the base frame, read once the whole chain is known.
    fn objects_seen(&mut self, topic: &str, msg: &Value, shared: &SharedRef) {
        let now = std::time::Instant::now();
        let base = self.iface.pose.base_frame.clone();
        let mut seen = Vec::new();
        if topic == TF_TOPIC || topic == TF_STATIC_TOPIC {
            let p = &self.iface.pose;
            let arm_reads =
                p.source == PoseSource::Tf && (topic == p.topic || topic == p.static_topic);
            let children = if arm_reads {
                // `protocol::read` puts them in the tree, just after this: do it first.
                let _ = protocol::read_tf(&mut self.tf, topic, msg);
                protocol::tf_children(msg)
            } else {
                match protocol::read_tf(&mut self.tf, topic, msg) {
                    Ok(c) => c,
                    Err(e) => {
                        note(shared, &format!("{UNREADABLE}: {e}"));
                        return;
                    }
                }
            };
            for (name, source) in &self.objects {
                if let ObjectSource::Frame(f) = source
                    && children.iter().any(|c| c == frame_name(f))
                    && let Some(iso) = self.tf.lookup(&base, f)
                {
                    seen.push((name.clone(), Pose(iso)));
                }
            }
        }
        for (name, source) in &self.objects {
            if let ObjectSource::Topic { topic: t } = source
                && t == topic
            {
                match protocol::pose_stamped(msg, topic, &base) {
                    Ok(p) => seen.push((name.clone(), p)),
                    Err(e) => note(shared, &format!("{UNREADABLE}: {e}")),
                }
            }
        }
        if !seen.is_empty() {
            let mut s = lock(shared);
            for (name, pose) in seen {
                s.objects.insert(name, (pose, now));
            }
        }
    }

    async fn on_tick(
        &mut self,
        command_timeout: Duration,
        stale: Duration,
        shared: &SharedRef,
    ) -> Result<bool, LinkError> {
        let now = Instant::now();
        let since = self.measured.unwrap_or(self.opened);
        if now.duration_since(since) > stale {
            let why = match (&self.last_error, self.measured) {
                (Some(e), _) => format!(": {e}"),
                (None, None) if self.iface.pose.source == PoseSource::Tf => format!(
                    " (no TF chain from {} to {} yet)",
                    self.iface.pose.base_frame, self.iface.pose.tool_frame
                ),
                _ => String::new(),
            };
            return Err(LinkError::Stale {
                topic: self.iface.pose.topic.clone(),
                ms: now.duration_since(since).as_millis(),
                why,
            });
        }
        if let Some(p) = &mut self.probe
            && !p.late
            && now.duration_since(p.sent) > self.confirm_timeout
        {
            p.late = true;
            let text = format!(
                "{UNCONFIRMED}: rosbridge has not answered the call sent after the zero twist \
                 within {} ms; the arm may not have heard the stop",
                self.confirm_timeout.as_millis()
            );
            let mut s = lock(shared);
            s.unconfirmed_stop = Some(text.clone());
            if s.note(text.clone()) {
                tracing::error!("{text}");
            }
        }
        for r in 0..self.required.len() {
            if self.required[r].retry_at.is_some_and(|at| now >= at) {
                self.try_required(r).await?;
            }
        }
        if self.twist.is_zero() {
            return Ok(false);
        }
        // The caller's control loop went quiet while the arm moves: stop it here.
        if now.duration_since(self.last_motion) > command_timeout {
            tracing::warn!(
                "no motion command for {} ms: stopping the arm",
                command_timeout.as_millis()
            );
            self.stop().await?;
            set_twist(shared, Twist::ZERO);
            return Ok(false);
        }
        // A controller that needs the twist repeated gets it, freshly stamped, while the
        // caller renews it (the backstop above ends it when the caller goes quiet).
        if let Some(k) = self.keepalive
            && now.duration_since(self.published) >= k
        {
            self.issued = SystemTime::now();
            self.publish_twist(self.twist).await?;
        }
        Ok(false)
    }

    /// The goodbye: the stop (a zero twist and its call), then the connection is kept, still
    /// read, until the call's answer confirms the stop or `stop_confirm_ms` has passed, then
    /// closed. rosbridge drops what it has not handled of a client that closes, so closing
    /// at once could lose the zero twist. What came of it is logged and left in `Shared`.
    async fn close(&mut self, shared: &SharedRef) {
        let sent = timeout(CLOSE_WAIT, self.stop()).await;
        let outcome = match sent {
            Err(_) => Err(format!(
                "the stop could not be sent at exit: rosbridge took no message for {} ms",
                CLOSE_WAIT.as_millis()
            )),
            Ok(Err(e)) => Err(format!("the stop could not be sent at exit: {e}")),
            Ok(Ok(())) => self.await_confirmation().await,
        };
        {
            let mut s = lock(shared);
            match outcome {
                Ok(ms) => {
                    tracing::info!("rosbridge confirmed the stop at exit in {ms} ms");
                    s.unconfirmed_stop = None;
                }
                Err(why) => {
                    tracing::error!("{why}");
                    s.unconfirmed_stop = Some(why);
                }
            }
        }
        let _ = timeout(CLOSE_WAIT, self.ws.close(None)).await;
    }

    /// Reads the socket until the latest stop's call is answered (its time in ms) or the
    /// confirmation's timeout has passed.
    async fn await_confirmation(&mut self) -> Result<u128, String> {
        let Some(p) = &self.probe else {
            return Ok(0);
        };
        let (id, sent) = (p.id.clone(), p.sent);
        let deadline = sent + self.confirm_timeout;
        let answered = tokio::time::timeout_at(deadline, async {
            while let Some(frame) = self.ws.next().await {
                let Ok(Message::Text(text)) = frame else {
                    match frame {
                        Ok(Message::Close(_)) | Err(_) => return false,
                        _ => continue,
                    }
                };
                if let Ok(Incoming::ServiceResponse { id: got, .. }) =
                    protocol::parse(text.as_str())
                    && got == id
                {
                    return true;
                }
            }
            false
        })
        .await;
        match answered {
            Ok(true) => Ok(sent.elapsed().as_millis()),
            Ok(false) => Err(
                "rosbridge closed the connection before it confirmed the stop at exit: the arm \
                 may not have heard it"
                    .into(),
            ),
            Err(_) => Err(format!(
                "rosbridge did not confirm the stop at exit within {} ms (no answer to the call \
                 sent after the zero twist): the arm may not have heard it",
                self.confirm_timeout.as_millis()
            )),
        }
    }
}

fn set_twist(shared: &SharedRef, t: Twist) {
    lock(shared).twist = t;
}

fn note(shared: &SharedRef, text: &str) {
    if lock(shared).note(text.to_string()) {
        tracing::warn!("{text}");
    }
}
