//! The e-stop on the study's screens, against the fake Kortex arm (tests/common/fake_kortex.rs)
//! on loopback: `lams study run --arm kortex` on a pseudo-terminal (util-linux's `script`),
//! the arm brought home with `h` held, then Space. The stop must be the latched emergency stop
//! of every other screen: ApplyEmergencyStop reaches the arm, homing stops and does not resume
//! while `h` is still held, the screen says so, and Enter at the robot PC releases it.
//!
//! Real time (a TCP server and lams' client thread), so every wait is a condition polled with a
//! generous deadline and the distances carry wide margins.

mod common;
mod support;

use common::fake_kortex::{FakeKortex, PASSWORD, Request, USER};
use lams::core::task::Task;
use std::io::Write;
use std::time::{Duration, Instant};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn moving(r: &Request) -> bool {
    matches!(r, Request::Twist { twist, .. } if !twist.is_zero())
}

/// `h` as a held key gives it (a repeat every 50 ms) for `d`, with `also` sent once at the start.
fn hold_h(keys: &mut impl Write, d: Duration, also: &[u8]) {
    keys.write_all(also).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < d {
        keys.write_all(b"h").unwrap();
        keys.flush().unwrap();
        std::thread::sleep(ms(50));
    }
}

/// The terminal program and lams under it, killed whatever the test's outcome.
struct Running(std::process::Child);

impl Drop for Running {
    fn drop(&mut self) {
        let pid = self.0.id();
        if let Ok(children) = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")) {
            for child in children.split_whitespace() {
                let _ = std::process::Command::new("kill")
                    .args(["-KILL", child])
                    .status();
            }
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn space_while_homing_a_kortex_arm_is_the_latched_emergency_stop() {
    let start = Task::load("water-pouring", None).unwrap().start;
    let mut away = start.to_kinova();
    away[0] += 6.0;
    let fake = FakeKortex::start(away);
    let home = tempfile::tempdir().unwrap();
    let config = home.path().join("config/lams");
    std::fs::create_dir_all(&config).unwrap();
    std::fs::write(
        config.join("config.toml"),
        format!(
            "[kortex]\nip = \"127.0.0.1\"\nport = {}\nusername = \"{USER}\"\npassword = \"{PASSWORD}\"\n",
            fake.addr.port()
        ),
    )
    .unwrap();
    let logs = home.path().join("logs");
    let mut child = Running(support::lams_on_a_terminal(
        home.path(),
        &format!(
            "study run --participant P01 --tasks water-pouring --trials 1 --participants 4 \
             --arm kortex --no-attach --log-dir '{}'",
            logs.display()
        ),
    ));
    let distance = |fake: &FakeKortex| fake.state().arm_state().pose.distance_cm(&start);
    assert!(
        fake.wait_for(Duration::from_secs(20), |s| !s.sessions().is_empty()),
        "the study screen logged in to the arm"
    );
    std::thread::sleep(ms(1500));
    let before = distance(&fake);
    assert!((before - 6.0).abs() < 0.5, "{before}");
    let mut keys = child.0.stdin.take().unwrap();
    // h held: the arm comes toward the start.
    hold_h(&mut keys, ms(1500), b"");
    let homing = distance(&fake);
    assert!(
        homing < before - 0.5,
        "homing: {before:.2} → {homing:.2} cm"
    );
    // Space, h still held for 2 s more.
    let pressed = Instant::now();
    hold_h(&mut keys, ms(2000), b" ");
    let stopped_at = distance(&fake);
    hold_h(&mut keys, ms(1000), b"");
    let later = distance(&fake);
    let log = fake.state().log.clone();
    let estop = log
        .iter()
        .find(|r| r.request == Request::EmergencyStop)
        .map(|r| r.at);
    let Some(estop) = estop else {
        let motion: Vec<&Request> = log
            .iter()
            .map(|r| &r.request)
            .filter(|r| !matches!(r, Request::GetPose | Request::GetGripper(_)))
            .collect();
        panic!("no ApplyEmergencyStop reached the arm; it was sent: {motion:?}")
    };
    assert!(
        estop.duration_since(pressed) < ms(500),
        "the stop went out at once"
    );
    let after: Vec<_> = log
        .iter()
        .filter(|r| r.at > estop && moving(&r.request))
        .collect();
    assert!(after.is_empty(), "homing went on after the stop: {after:?}");
    assert!(
        (later - stopped_at).abs() < 0.2,
        "no motion while h is held: {stopped_at:.2} → {later:.2} cm"
    );
    // Enter at the robot PC releases it (the arm's stop cleared); h held through the release
    // still does not move the arm: it must be let go first.
    let released = Instant::now();
    hold_h(&mut keys, ms(1500), b"\r");
    let log = fake.state().log.clone();
    assert!(
        log.iter()
            .any(|r| r.at > released && r.request == Request::ClearFaults),
        "the release cleared the arm's stop"
    );
    assert!(
        !log.iter().any(|r| r.at > estop && moving(&r.request)),
        "h held through the release does not resume homing"
    );
    keys.write_all(b"q").unwrap();
    keys.flush().unwrap();
    let mut out = Vec::new();
    use std::io::Read;
    child
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_end(&mut out)
        .unwrap();
    let status = child.0.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let screen = support::terminal_words(&out);
    assert!(
        screen.contains("E-STOP — pressed at the robot PC's terminal"),
        "{screen}"
    );
    assert!(screen.contains("study paused at 0 of 4 trials"), "{screen}");
}
