//! lams' Kortex backend against the fake arm on loopback: login, a teleoperated trial,
//! the watchdogs, a frozen client process, a dropped link, bad frames both ways, the e-stop
//! under a slow arm, and faults reaching the screen.
//!
//! These run in real time (a TCP server and a client thread cannot share a virtual clock), so
//! every wait is a condition polled with a generous deadline (`WAIT`), and timing asserts carry
//! wide margins for a loaded 2-core machine; the exact timing rules are tested in virtual time
//! in tests/safety.rs.

mod common;

use common::fake_kortex::{Event, FakeKortex, Misbehave, PASSWORD, Request, USER};
use lams::arm::kortex::frame::{self, Frame, FrameType, FunctionUid, Header, MAGIC};
use lams::arm::kortex::messages::{CartesianReferenceFrame, GripperMode, ServoingMode};
use lams::arm::kortex::{KortexArm, KortexConfig, LinkState, Password};
use lams::arm::safety::{Safe, SafetyConfig};
use lams::arm::{ArmBackend, ArmCommand, ArmError};
use lams::core::task::Task;
use lams::core::{Direction, Stick, Twist};
use lams::session::{
    Event as SessionEvent, InputSource, LogRecord, Method, Session, Setup, methods,
};
use lams::sim::lockstep::Lockstep;
use lams::store::config::Config;
use nalgebra::Vector3;
use std::io::{BufRead, Read, Write};
use std::time::{Duration, Instant};

/// Deadline for anything that normally takes milliseconds.
const WAIT: Duration = Duration::from_secs(10);
const PAD: InputSource = InputSource::Gamepad;
const START: [f64; 6] = [40.0, 35.0, 20.0, 180.0, 0.0, 90.0];

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn config(fake: &FakeKortex) -> KortexConfig {
    KortexConfig {
        ip: "127.0.0.1".into(),
        port: fake.addr.port(),
        username: USER.into(),
        password: Password::new(PASSWORD),
        connection_timeout_ms: 500,
        reconnect_min_ms: 20,
        reconnect_max_ms: 200,
        ..KortexConfig::default()
    }
}

fn connected(fake: &FakeKortex) -> KortexArm {
    KortexArm::connect(config(fake), WAIT).expect("the fake accepts the login")
}

fn up(v: f64) -> Twist {
    Twist {
        linear: Vector3::new(0.0, 0.0, v),
        ..Twist::ZERO
    }
}

fn is_moving_twist(r: &Request) -> bool {
    matches!(r, Request::Twist { twist, .. } if !twist.is_zero())
}

fn is_zero_twist(r: &Request) -> bool {
    matches!(r, Request::Twist { twist, .. } if twist.is_zero())
}

#[test]
fn logs_in_sets_single_level_servoing_and_stops_before_anything_else() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    let first: Vec<Request> = fake.state().on(1).into_iter().take(5).collect();
    assert_eq!(
        first,
        vec![
            Request::CreateSession {
                username: USER.into(),
                password_ok: true,
                // Long: the session's timeout only logs out; short: the connection's, which
                // stops the arm when lams goes silent.
                session_timeout_ms: 10_000,
                connection_timeout_ms: 500,
            },
            Request::SetServoingMode(ServoingMode::SingleLevel as i32),
            Request::Stop,
            Request::GetPose,
            Request::GetGripper(GripperMode::Position as i32),
        ]
    );
    // Every request after the login carries the session id the fake gave.
    assert!(
        fake.state()
            .log
            .iter()
            .skip(1)
            .all(|r| r.session_id == 0x101),
        "{:?}",
        fake.state().log
    );
    let s = arm.poll(Duration::from_secs(1)).unwrap();
    let k = s.pose.to_kinova();
    for (got, want) in k.iter().zip(START) {
        assert!((got - want).abs() < 1e-3, "{k:?}");
    }
    assert!((s.gripper - 0.5).abs() < 1e-6);
    assert!(s.faults.is_empty());
    // Polled at 50 Hz: within a generous second, dozens of pose requests.
    assert!(fake.wait_for(
        WAIT,
        |s| s.on(1).iter().filter(|r| **r == Request::GetPose).count() >= 20
    ));
    drop(arm);
    let tail = fake.state().on(1);
    let n = tail.len();
    assert_eq!(
        &tail[n - 2..],
        &[Request::Stop, Request::CloseSession],
        "stopped and closed the session on exit"
    );
    assert!(fake.wait_for(WAIT, |s| s.events.contains(&Event::ClosedByClient(1))));
}

#[test]
fn a_wrong_password_is_reported_without_showing_it() {
    let fake = FakeKortex::start(START);
    let secret = "not-the-password-7731";
    let mut arm = KortexArm::spawn(KortexConfig {
        password: Password::new(secret),
        ..config(&fake)
    })
    .unwrap();
    let e = arm.wait_connected(ms(1500)).unwrap_err().to_string();
    assert!(e.contains("login refused for user 'admin'"), "{e}");
    assert!(!e.contains(secret));
    let e = arm.poll(Duration::ZERO).unwrap_err();
    assert!(
        matches!(&e, ArmError::LinkLost(r) if r.contains("login refused")),
        "{e}"
    );
    assert!(!format!("{e:?}").contains(secret));
    // Motion is refused while not logged in, and nothing is queued for later.
    assert!(arm.send(&ArmCommand::Move(up(0.05))).is_err());
    assert!(!fake.state().log.iter().any(|r| is_moving_twist(&r.request)));
}

/// A session on the water-pouring task with the manual method, through the safety layer, on
/// the Kortex backend.
fn trial(fake: &FakeKortex) -> Lockstep {
    let config = Config::default();
    let task = Task::load("water-pouring", None).unwrap();
    let setup = Setup {
        trial: Some(1),
        arm: "Kinova Gen3 (fake)".into(),
        ..Setup::new(task, 0, &config)
    };
    let session = Session::new(
        setup,
        methods::method(Method::Manual, &Default::default()).unwrap(),
    )
    .unwrap();
    let arm = Safe::new(connected(fake), SafetyConfig::default()).unwrap();
    let mut rig = Lockstep::new(session, Box::new(arm), config.control.rate_hz);
    rig.send(SessionEvent::Start);
    paced(&mut rig, None, ms(40));
    rig
}

/// Lockstep in step with the wall clock: one 20 ms control period, then 20 ms of real time,
/// so that the fake arm (integrating in real time) moves as the session expects.
fn paced(rig: &mut Lockstep, stick: Option<Stick>, duration: Duration) {
    for _ in 0..duration.as_millis() / 20 {
        match stick {
            Some(s) => rig.hold(PAD, s, ms(20)),
            None => rig.advance(ms(20)),
        }
        std::thread::sleep(ms(20));
    }
}

fn task_start() -> [f64; 6] {
    Task::load("water-pouring", None).unwrap().start.to_kinova()
}

#[test]
fn a_scripted_trial_teleoperates_the_fake_arm() {
    let fake = FakeKortex::start(task_start());
    let mut rig = trial(&fake);
    let x0 = fake.state().arm_state().pose.position_cm().x;
    // Up is "move forward" in the manual method's start mode.
    paced(&mut rig, Some(Stick::new(0.0, 1.0)), ms(600));
    paced(&mut rig, Some(Stick::NEUTRAL), ms(200));
    assert!(fake.wait_for(WAIT, |s| s.motion_on(1).last() == Some(&Request::Stop)));
    let motion = fake.state().motion_on(1);
    let twists: Vec<_> = motion
        .iter()
        .filter_map(|r| match r {
            Request::Twist {
                reference_frame,
                twist,
            } if !twist.is_zero() => Some((*reference_frame, *twist)),
            _ => None,
        })
        .collect();
    assert!(twists.len() >= 10, "renewed every period: {}", twists.len());
    for (frame, t) in &twists {
        assert_eq!(*frame, CartesianReferenceFrame::Mixed as i32);
        assert!((t.linear.x - 0.08).abs() < 1e-6 && t.linear.y == 0.0 && t.linear.z == 0.0);
    }
    // Letting go: a zero twist, then Stop.
    let last_moving = motion.iter().rposition(is_moving_twist).unwrap();
    assert!(is_zero_twist(&motion[last_moving + 1]), "{motion:?}");
    assert_eq!(motion[last_moving + 2], Request::Stop);
    let x1 = fake.state().arm_state().pose.position_cm().x;
    // 0.6 s at 8 cm/s is 4.8 cm; real-time pacing on a busy machine may give less.
    assert!(x1 - x0 > 1.0, "the fake arm moved forward: {x0} → {x1}");
    // The session saw the arm move through the measured pose.
    let seen = rig.session.arm_state().unwrap().pose.position_cm().x;
    assert!((seen - x1).abs() < 0.5, "{seen} vs {x1}");

    // D-pad Up three times: forward → up → pitch up → open gripper; then open it.
    for _ in 0..3 {
        rig.send(SessionEvent::DPad(Direction::Up));
        paced(&mut rig, Some(Stick::NEUTRAL), ms(600));
    }
    paced(&mut rig, Some(Stick::new(0.0, 1.0)), ms(200));
    paced(&mut rig, Some(Stick::NEUTRAL), ms(100));
    let gripper_commands = |s: &mut common::fake_kortex::State| {
        s.motion_on(1)
            .iter()
            .filter(|r| matches!(r, Request::Gripper { .. }))
            .count()
    };
    assert!(fake.wait_for(WAIT, |s| gripper_commands(s) >= 2));
    let grip: Vec<_> = fake
        .state()
        .motion_on(1)
        .into_iter()
        .filter_map(|r| match r {
            Request::Gripper {
                mode,
                finger,
                value,
            } => Some((mode, finger, value)),
            _ => None,
        })
        .collect();
    let speed = GripperMode::Speed as i32;
    assert_eq!(
        grip,
        vec![(speed, 1, 0.1), (speed, 1, 0.0)],
        "the study's speed of 0.1 at full deflection, sent on change only"
    );
    drop(rig);
    assert_eq!(fake.state().on(1).last(), Some(&Request::CloseSession));
}

#[test]
fn when_the_stick_stops_the_fake_sees_a_zero_twist_and_stop() {
    let fake = FakeKortex::start(START);
    let mut safe = Safe::new(connected(&fake), SafetyConfig::default()).unwrap();
    let t0 = Instant::now();
    safe.poll(t0.elapsed()).unwrap();
    for _ in 0..10 {
        safe.send(&ArmCommand::Move(up(0.05))).unwrap();
        std::thread::sleep(ms(10));
        safe.poll(t0.elapsed()).unwrap();
    }
    // The stick's commands stop; the control loop goes on polling.
    for _ in 0..30 {
        std::thread::sleep(ms(10));
        let _ = safe.poll(t0.elapsed());
    }
    assert!(fake.wait_for(WAIT, |s| {
        let m = s.motion_on(1);
        m.iter().any(is_moving_twist) && m.last() == Some(&Request::Stop)
    }));
    let st = fake.state();
    let log: Vec<_> = st
        .log
        .iter()
        .filter(|r| {
            r.conn == 1
                && (matches!(r.request, Request::Twist { .. }) || r.request == Request::Stop)
        })
        .collect();
    let last_moving = log
        .iter()
        .rposition(|r| is_moving_twist(&r.request))
        .unwrap();
    let zero = log[last_moving + 1];
    let stop = log[last_moving + 2];
    assert!(
        is_zero_twist(&zero.request) && stop.request == Request::Stop,
        "{log:?}"
    );
    let gap = stop.at.duration_since(log[last_moving].at);
    // The layer fires on the first poll past 100 ms (exactly so in virtual time, in
    // tests/safety.rs); here 10 ms polling and scheduling add to it, so the bound is generous.
    assert!(gap >= ms(90) && gap < ms(600), "{gap:?}");
}

#[test]
fn a_hung_control_loop_is_stopped_by_the_client_itself() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    arm.send(&ArmCommand::Move(up(0.05))).unwrap();
    // Nothing more from the caller (no polls, no sends): the client thread stops the arm
    // after command_timeout_ms (250).
    let sent = Instant::now();
    // (The login's own Stop comes before the twist; wait for one after it.)
    assert!(fake.wait_for(WAIT, |s| {
        let m = s.motion_on(1);
        m.iter().any(is_moving_twist) && m.last() == Some(&Request::Stop)
    }));
    let m = fake.state().motion_on(1);
    assert!(
        is_moving_twist(&m[m.len() - 3]) && is_zero_twist(&m[m.len() - 2]),
        "{m:?}"
    );
    assert!(sent.elapsed() >= ms(240));
    assert!(fake.state().arm_state().twist.is_zero());
}

/// Not a test on its own: the child process of the SIGSTOP test, which re-runs this binary
/// with only this function and the fake's port in the environment.
#[test]
fn child_process_holding_a_connection() {
    let Ok(port) = std::env::var("LAMS_KORTEX_CHILD_PORT") else {
        return;
    };
    let config = KortexConfig {
        ip: "127.0.0.1".into(),
        port: port.parse().unwrap(),
        username: USER.into(),
        password: Password::new(PASSWORD),
        connection_timeout_ms: 500,
        ..KortexConfig::default()
    };
    let arm = KortexArm::spawn(config).unwrap();
    arm.wait_connected(WAIT).unwrap();
    let mut safe = Safe::new(arm, SafetyConfig::default()).unwrap();
    let t0 = Instant::now();
    let mut told = false;
    // Bounded, should the parent fail to kill it.
    while t0.elapsed() < Duration::from_secs(30) {
        let _ = safe.poll(t0.elapsed());
        let _ = safe.send(&ArmCommand::Move(up(0.02)));
        if !told {
            println!("LAMS-CHILD moving");
            std::io::stdout().flush().unwrap();
            told = true;
        }
        std::thread::sleep(ms(20));
    }
}

/// Kills the child when the test ends, however it ends.
struct ChildGuard(std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn signal(pid: u32, sig: &str) {
    let ok = std::process::Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill(1) runs")
        .success();
    assert!(ok, "kill {sig} {pid}");
}

#[test]
fn a_frozen_client_process_is_stopped_by_the_arm_side_inactivity_timeout() {
    let fake = FakeKortex::start(START);
    let child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_process_holding_a_connection",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("LAMS_KORTEX_CHILD_PORT", fake.addr.port().to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("re-run the test binary");
    let mut child = ChildGuard(child);
    let pid = child.0.id();
    let stdout = child.0.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if line.contains("LAMS-CHILD moving") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(WAIT).expect("the child connects and moves");
    assert!(fake.wait_for(WAIT, |s| s.on(1).iter().any(is_moving_twist)));
    assert!(
        !fake.state().arm_state().twist.is_zero(),
        "the fake arm moves"
    );

    signal(pid, "-STOP");
    let frozen = Instant::now();
    assert!(
        fake.wait_for(WAIT, |s| s.events.contains(&Event::InactivityTimeout(1))),
        "{:?}",
        fake.state().events
    );
    let after = frozen.elapsed();
    // The fake's timeout is the 500 ms lams asked for at login.
    assert!(after >= ms(400), "{after:?}");
    let mut st = fake.state();
    assert!(
        st.arm_state().twist.is_zero(),
        "the arm side stopped the arm"
    );
    let a = st.arm_state().pose;
    drop(st);
    std::thread::sleep(ms(200));
    assert_eq!(fake.state().arm_state().pose, a);
    signal(pid, "-CONT");
}

/// Drives the fake arm forward, lets `cut` break the link while the user keeps pushing, and
/// checks the recovery: a second session whose first motion request is Stop, no motion while
/// the stick stays held, motion after a release and a new push. Returns the session's notice
/// of the lost link.
fn recovers_after(cut: impl FnOnce(&FakeKortex)) -> String {
    let fake = FakeKortex::start(task_start());
    let mut rig = trial(&fake);
    let push = Some(Stick::new(0.0, 1.0));
    paced(&mut rig, push, ms(300));
    assert!(!fake.state().arm_state().twist.is_zero());

    cut(&fake);
    // The user keeps pushing through the outage and after it.
    let t = Instant::now();
    // Until the new connection's login has got as far as its Stop.
    while t.elapsed() < WAIT && fake.state().motion_on(2).is_empty() {
        paced(&mut rig, push, ms(20));
    }
    assert_eq!(fake.state().sessions(), vec![1, 2], "reconnected");
    let notice = rig.io.logs.iter().find_map(|l| match l {
        LogRecord::Notice { message, .. } if message.starts_with("Arm link lost") => {
            Some(message.clone())
        }
        _ => None,
    });
    let notice = notice.expect("the session was told");
    // The fake kept its last twist when the link broke (the worst case); the reconnect
    // stopped it before anything else moved.
    let m2 = fake.state().motion_on(2);
    assert_eq!(m2.first(), Some(&Request::Stop), "{m2:?}");
    paced(&mut rig, push, ms(400));
    assert!(
        !fake.state().motion_on(2).iter().any(is_moving_twist),
        "a stick held through the outage does not move the arm"
    );
    let mut st = fake.state();
    assert!(st.arm_state().twist.is_zero());
    let still = st.arm_state().pose;
    drop(st);
    // Let go, push again: now it moves, on the new connection.
    paced(&mut rig, Some(Stick::NEUTRAL), ms(100));
    paced(&mut rig, push, ms(300));
    assert!(fake.wait_for(WAIT, |s| s.motion_on(2).iter().any(is_moving_twist)));
    assert!(fake.wait_for(WAIT, |s| s.arm_state().pose != still));
    assert!(
        fake.wait_for(WAIT, |s| s.events.contains(&Event::ClosedByClient(1))
            || s.events.contains(&Event::Dropped(1)))
    );
    notice
}

#[test]
fn a_dropped_link_is_reported_reconnected_and_the_arm_waits_for_new_input() {
    recovers_after(FakeKortex::drop_connections);
}

#[test]
fn bad_frames_from_the_arm_close_the_connection_and_the_client_recovers() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    let cases = [
        (Misbehave::BadMagic, "magic"),
        (Misbehave::TooLong, "over the limit"),
        (Misbehave::Truncated, "ended inside a frame"),
        (Misbehave::BadProtobuf, "does not decode"),
        (Misbehave::BadPose, "pose does not decode"),
    ];
    for (i, (m, words)) in cases.into_iter().enumerate() {
        let conn = i as u32 + 1;
        fake.misbehave(m);
        let t = Instant::now();
        let reason = loop {
            match arm.poll(Duration::ZERO) {
                Err(ArmError::LinkLost(r)) => break r,
                _ if t.elapsed() > WAIT => panic!("{m:?}: the client did not notice"),
                _ => std::thread::sleep(ms(2)),
            }
        };
        assert!(reason.contains(words), "{m:?}: {reason}");
        // The client closed that connection and came back on a new one.
        assert!(
            fake.wait_for(WAIT, |s| s.events.contains(&Event::ClosedByClient(conn))),
            "{m:?}: {:?}",
            fake.state().events
        );
        arm.wait_connected(WAIT).unwrap();
        assert_eq!(arm.link(), LinkState::Up);
    }
}

/// A raw client for the fake, to send it what lams never would.
fn raw(fake: &FakeKortex) -> std::net::TcpStream {
    let s = std::net::TcpStream::connect(fake.addr).unwrap();
    s.set_read_timeout(Some(WAIT)).unwrap();
    s
}

/// Reads until the fake closes the connection; returns what it sent.
fn until_closed(mut s: std::net::TcpStream) -> Vec<u8> {
    let mut out = vec![];
    s.read_to_end(&mut out).expect("closed, not timed out");
    out
}

#[test]
fn bad_frames_from_a_client_close_the_connection_and_the_fake_carries_on() {
    let fake = FakeKortex::start(START);
    let keep_alive = Frame::new(Header::request(FunctionUid::KEEP_ALIVE, 0, 1), vec![])
        .encode()
        .unwrap();

    let mut s = raw(&fake);
    let mut bad = keep_alive.clone();
    bad[0] = 0;
    s.write_all(&bad).unwrap();
    assert!(until_closed(s).is_empty());

    let mut s = raw(&fake);
    s.write_all(&MAGIC).unwrap();
    s.write_all(&(1u32 << 30).to_be_bytes()).unwrap();
    assert!(until_closed(s).is_empty());

    let mut s = raw(&fake);
    s.write_all(&keep_alive[..keep_alive.len() - 5]).unwrap();
    s.shutdown(std::net::Shutdown::Write).unwrap();
    assert!(until_closed(s).is_empty());

    let mut s = raw(&fake);
    s.write_all(&MAGIC).unwrap();
    s.write_all(&3u32.to_be_bytes()).unwrap();
    s.write_all(&[0x0f, 0x01, 0x02]).unwrap();
    assert!(until_closed(s).is_empty());

    // An unknown function: an error answer, then the close.
    let mut s = raw(&fake);
    let unknown = Frame::new(Header::request(FunctionUid(0x2_0999), 0, 7), vec![]);
    s.write_all(&unknown.encode().unwrap()).unwrap();
    let reply = until_closed(s);
    let f = Frame::decode(&reply).expect("one well-formed error frame");
    assert_eq!(f.header.frame_type, FrameType::Response);
    assert_eq!(f.header.message_id, 7);
    assert_eq!((f.header.error_code, f.header.error_sub_code), (1, 5));

    let events = fake.state().events.clone();
    let violations: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            Event::Violation(c, why) => Some((*c, why.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(violations.len(), 4, "{events:?}");
    assert!(violations[0].1.contains("magic"));
    assert!(violations[1].1.contains("over the limit"));
    assert!(violations[2].1.contains("ended inside a frame"));
    assert!(violations[3].1.contains("does not decode"));
    // Still serving: lams logs in.
    let _arm = connected(&fake);
}

#[test]
fn the_e_stop_goes_out_while_a_twist_is_unanswered() {
    let fake = FakeKortex::start(START);
    let mut safe = Safe::new(connected(&fake), SafetyConfig::default()).unwrap();
    safe.poll(Duration::ZERO).unwrap();
    // The arm takes 600 ms to answer twists (and, answering in order, everything after them).
    fake.delay(FunctionUid::SEND_TWIST_COMMAND, ms(600));
    safe.send(&ArmCommand::Move(up(0.05))).unwrap();
    safe.send(&ArmCommand::EmergencyStop).unwrap();
    assert!(fake.wait_for(WAIT, |s| s.on(1).contains(&Request::EmergencyStop)));
    let st = fake.state();
    assert!(
        !st.events
            .contains(&Event::Responded(1, FunctionUid::SEND_TWIST_COMMAND)),
        "the e-stop arrived while the twist was still unanswered"
    );
    drop(st);
    assert!(
        fake.state()
            .arm_state()
            .faults
            .contains(&"emergency stop".to_string())
    );
    // And the layer refuses motion until faults are cleared.
    assert!(safe.send(&ArmCommand::Move(up(0.05))).is_err());
}

/// Sends one twist and waits for the faults the arm's answer brings.
fn faults_after_a_push(arm: &mut KortexArm) -> Vec<String> {
    arm.send(&ArmCommand::Move(up(0.05))).unwrap();
    let t = Instant::now();
    loop {
        let s = arm.poll(Duration::ZERO).unwrap();
        if !s.faults.is_empty() || t.elapsed() > WAIT {
            return s.faults;
        }
        std::thread::sleep(ms(5));
    }
}

#[test]
fn faults_the_arm_reports_reach_the_arm_state_and_clear_on_request() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    // Someone presses the e-stop button on the arm itself.
    fake.state()
        .arm_send(ArmCommand::EmergencyStop)
        .expect("the sim takes it");
    let faults = faults_after_a_push(&mut arm);
    assert_eq!(
        faults,
        vec![
            "SendTwistCommand refused: device error / robot in emergency stop: robot in \
             emergency stop"
                .to_string()
        ]
    );
    arm.send(&ArmCommand::ClearFaults).unwrap();
    assert!(arm.poll(Duration::ZERO).unwrap().faults.is_empty());
    assert!(fake.wait_for(WAIT, |s| s.on(1).contains(&Request::ClearFaults)));
    arm.send(&ArmCommand::Move(up(0.05))).unwrap();
    assert!(fake.wait_for(WAIT, |s| !s.arm_state().twist.is_zero()));
    std::thread::sleep(ms(100));
    assert!(arm.poll(Duration::ZERO).unwrap().faults.is_empty());
}

#[test]
fn frames_written_by_the_client_decode_with_the_shared_reader() {
    // A sanity check that the fake and lams speak one format: the async reader on bytes
    // written by the sync encoder, back to back.
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let a = Frame::new(Header::request(FunctionUid::STOP, 1, 1), vec![]);
    let b = Frame::new(Header::request(FunctionUid::CLEAR_FAULTS, 1, 2), vec![]);
    let mut bytes = a.encode().unwrap();
    bytes.extend(b.encode().unwrap());
    rt.block_on(async {
        let mut r = bytes.as_slice();
        assert_eq!(
            frame::read_frame(&mut r, 1024).await.unwrap(),
            Some(a.clone())
        );
        assert_eq!(frame::read_frame(&mut r, 1024).await.unwrap(), Some(b));
    });
}

#[test]
fn an_arm_that_goes_silent_is_a_lost_link() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    // The arm stops answering pose requests (and, answering in order, everything else).
    fake.delay(
        FunctionUid::GET_MEASURED_CARTESIAN_POSE,
        Duration::from_secs(30),
    );
    let t = Instant::now();
    let reason = loop {
        match arm.poll(Duration::ZERO) {
            Err(ArmError::LinkLost(r)) => break r,
            _ if t.elapsed() > WAIT => panic!("the client did not notice"),
            _ => std::thread::sleep(ms(5)),
        }
    };
    // rpc_timeout_ms is 1000 (the pose also goes stale after 2000); whichever unanswered
    // request is found first, as answers go out in order.
    assert!(
        reason.contains("no answer to Get") || reason.contains("no measurement"),
        "{reason}"
    );
    assert!(t.elapsed() >= ms(900), "{:?}", t.elapsed());
    fake.delay(FunctionUid::GET_MEASURED_CARTESIAN_POSE, Duration::ZERO);
    arm.wait_connected(WAIT).unwrap();
}

#[test]
fn an_e_stop_pressed_while_the_link_is_down_is_applied_on_reconnect() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    fake.state().reject_logins = true;
    fake.drop_connections();
    let t = Instant::now();
    while arm.link() == LinkState::Up && t.elapsed() < WAIT {
        std::thread::sleep(ms(2));
    }
    assert!(matches!(
        arm.send(&ArmCommand::EmergencyStop),
        Err(ArmError::LinkLost(_))
    ));
    // Motion is not queued meanwhile.
    assert!(arm.send(&ArmCommand::Move(up(0.05))).is_err());
    fake.state().reject_logins = false;
    arm.wait_connected(WAIT).unwrap();
    let conn = *fake.state().sessions().last().unwrap();
    let m = fake.state().motion_on(conn);
    assert_eq!(m, vec![Request::Stop, Request::EmergencyStop]);
    let s = arm.poll(Duration::ZERO).unwrap();
    assert_eq!(s.faults, vec!["emergency stop".to_string()]);
    assert!(
        fake.state()
            .arm_state()
            .faults
            .contains(&"emergency stop".to_string())
    );
}

#[test]
fn an_expired_session_is_logged_in_again_and_the_arm_waits_for_a_new_push() {
    // The arm forgets the session while the TCP link stays open: every request is refused
    // with INVALID_SESSION from then on. lams closes that connection and logs in anew.
    let notice = recovers_after(FakeKortex::expire_sessions);
    assert!(notice.contains("ended lams' session"), "{notice}");
}

#[test]
fn odd_frames_mid_trial_are_skipped_and_the_trial_goes_on() {
    let fake = FakeKortex::start(task_start());
    let mut rig = trial(&fake);
    let push = Some(Stick::new(0.0, 1.0));
    paced(&mut rig, push, ms(200));
    let odd = [
        Misbehave::Odd(FrameType::Raw),
        Misbehave::Odd(FrameType::Ping),
        Misbehave::Odd(FrameType::Pong),
        Misbehave::Odd(FrameType::Notification),
        Misbehave::Odd(FrameType::Unknown(4)),
        Misbehave::Odd(FrameType::Unknown(15)),
        Misbehave::UnknownMessageId,
    ];
    for m in odd {
        fake.misbehave(m);
        assert!(
            fake.wait_for(WAIT, |s| s.misbehave_pending().is_none()),
            "{m:?} was sent"
        );
        let before = fake.state().arm_state().pose;
        paced(&mut rig, push, ms(100));
        assert!(
            fake.wait_for(WAIT, |s| s.arm_state().pose != before),
            "{m:?}: the arm goes on moving"
        );
    }
    paced(&mut rig, push, ms(200));
    // One connection throughout: nothing was dropped, no notice of a lost link.
    assert_eq!(fake.state().sessions(), vec![1]);
    assert!(
        !fake
            .state()
            .events
            .iter()
            .any(|e| matches!(e, Event::ClosedByClient(_) | Event::Violation(..))),
        "{:?}",
        fake.state().events
    );
    assert!(
        !rig.io
            .logs
            .iter()
            .any(|l| matches!(l, LogRecord::Notice { message, .. } if message.contains("link"))),
    );
    assert!(fake.state().arm_state().faults.is_empty());
}

#[test]
fn a_slow_set_servoing_mode_still_completes_the_login() {
    let fake = FakeKortex::start(START);
    // Three times the short RPC timeout: under the slow calls' 10 s.
    fake.delay(FunctionUid::SET_SERVOING_MODE, ms(3000));
    let mut arm = KortexArm::connect(config(&fake), WAIT).expect("login completes");
    assert_eq!(fake.state().sessions(), vec![1], "on the first connection");
    assert!(arm.poll(Duration::ZERO).is_ok());
    assert_eq!(arm.link(), LinkState::Up);
    // (On the live link, the fake answers in order, as a busy arm may: a slow ClearFaults
    // would hold back the polls behind it, and those keep the short timeout, so it is the
    // login where the slow timeout matters.)
    // The short timeout still holds for the twist path (a pose unanswered is a lost link
    // within about a second: an_arm_that_goes_silent_is_a_lost_link), and with the slow
    // calls' timeout set short the same login fails, naming the call.
    let fake2 = FakeKortex::start(START);
    fake2.delay(FunctionUid::SET_SERVOING_MODE, ms(3000));
    let quick = KortexArm::connect(
        KortexConfig {
            slow_rpc_timeout_ms: 1000,
            ..config(&fake2)
        },
        ms(2500),
    );
    let e = quick.err().expect("not within 1 s").to_string();
    assert!(e.contains("no answer to SetServoingMode"), "{e}");
}

#[test]
fn another_controller_holding_the_arm_is_said_plainly() {
    let fake = FakeKortex::start(START);
    let mut arm = connected(&fake);
    fake.state().other_controller = true;
    let faults = faults_after_a_push(&mut arm);
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert!(
        faults[0].starts_with("another controller holds the arm"),
        "{faults:?}"
    );
    assert!(faults[0].contains("Web App"), "{faults:?}");
    assert!(faults[0].contains("release control"), "{faults:?}");
    // Repeated refusals at the control rate are one fault, and the link stays up.
    for _ in 0..10 {
        arm.send(&ArmCommand::Move(up(0.05))).unwrap();
        std::thread::sleep(ms(20));
    }
    assert_eq!(arm.poll(Duration::ZERO).unwrap().faults.len(), 1);
    assert_eq!(arm.link(), LinkState::Up);
    // Control released in the Web App, faults cleared: the arm moves.
    fake.state().other_controller = false;
    arm.send(&ArmCommand::ClearFaults).unwrap();
    arm.send(&ArmCommand::Move(up(0.05))).unwrap();
    assert!(fake.wait_for(WAIT, |s| !s.arm_state().twist.is_zero()));
}

#[test]
fn a_trial_on_the_arm_starts_from_its_measured_pose_and_warns_when_it_is_far() {
    // Where a Gen3 stood on first contact: 32 cm and 90° from the task's start pose.
    let away = [57.6, 0.1, 43.4, 90.0, 0.0, 90.0];
    let fake = FakeKortex::start(away);
    let rig = trial(&fake);
    let at_start = rig
        .session
        .arm_state()
        .expect("measured before the start")
        .pose;
    for (got, want) in at_start.to_kinova().iter().zip(away) {
        assert!((got - want).abs() < 1e-3, "{:?}", at_start.to_kinova());
    }
    let notices: Vec<&str> = rig
        .io
        .logs
        .iter()
        .filter_map(|l| match l {
            LogRecord::Notice { message, .. } => Some(message.as_str()),
            _ => None,
        })
        .collect();
    assert!(
        notices
            .iter()
            .any(|m| m.starts_with("The arm is 32 cm and 90° from the task's start pose")),
        "{notices:?}"
    );
    assert!(!notices.iter().any(|m| m.starts_with("Waiting for the arm")));
}
