//! `lams study run --arm ros` against the fake rosbridge, on a pseudo-terminal (util-linux's
//! `script`): a real arm is not where the next trial starts, so the study screen says how far
//! it is, and holding `h` brings it toward the start pose through rosbridge; letting go stops
//! it; `q` pauses the study. And homing itself on the interface of each ROS preset.
//!
//! Real time (a WebSocket server and a client thread), so every wait is a condition polled
//! with a generous deadline and the distances carry wide margins.

mod common;
mod support;

use common::fake_rosbridge::FakeRosbridge;
use crossterm::event::KeyEventKind;
use lams::core::homing::Homing;
use lams::core::task::Task;
use lams::runtime::study::{HomeArm, HomeKey};
use lams::store::config::{ArmKind, Config};
use std::io::Write;
use std::time::{Duration, Instant};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

#[test]
fn a_study_on_a_ros_arm_brings_it_home_while_h_is_held() {
    let start = Task::load("water-pouring", None).unwrap().start;
    // 6 cm in front of the first trial's start.
    let mut away = start.to_kinova();
    away[0] += 6.0;
    let fake = FakeRosbridge::start("moveit_servo", away);
    let home = tempfile::tempdir().unwrap();
    let logs = home.path().join("logs");
    let mut child = support::lams_on_a_terminal(
        home.path(),
        &format!(
            "study run --participant P01 --tasks water-pouring --trials 1 --participants 4 \
             --arm ros --ros-preset moveit_servo --ros-url {} --no-attach --log-dir '{}'",
            fake.url,
            logs.display()
        ),
    );
    let distance = |fake: &FakeRosbridge| fake.state().arm_state().pose.distance_cm(&start);
    assert!(
        fake.wait_for(Duration::from_secs(20), |s| !s.connections().is_empty()),
        "the study screen connected to the arm"
    );
    // The screen is up once the arm is measured; nothing moves before h.
    std::thread::sleep(ms(1500));
    let before = distance(&fake);
    assert!((before - 6.0).abs() < 0.5, "{before}");
    let mut keys = child.stdin.take().unwrap();
    // Key repeats, as a held key gives them, for 3 s.
    for _ in 0..60 {
        keys.write_all(b"h").unwrap();
        keys.flush().unwrap();
        std::thread::sleep(ms(50));
    }
    // Let go: the hold ends, the arm stops and stays where it is.
    std::thread::sleep(ms(1000));
    let held = distance(&fake);
    std::thread::sleep(ms(1000));
    let later = distance(&fake);
    let still = fake.state().arm_state().twist;
    keys.write_all(b"q").unwrap();
    keys.flush().unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    assert!(
        held < before - 2.0,
        "the arm came toward the start: {before:.1} → {held:.1} cm"
    );
    assert!(still.is_zero(), "stopped after h: {still:?}");
    assert!(
        (later - held).abs() < 0.2,
        "no motion after h: {held:.2} → {later:.2} cm"
    );
    let screen = support::terminal_words(&out.stdout);
    assert!(
        screen.contains("6.0 cm and 0° from the start pose: hold h to bring it there"),
        "{screen}"
    );
    assert!(!screen.contains("simulated"), "{screen}");
    // The terminal carries lams' stderr too.
    assert!(screen.contains("study paused at 0 of 4 trials"), "{screen}");
    // Nothing was run, skipped or marked: the participant's folder holds only the pre-flight
    // record, which found the arm 6 cm from the start (and no LLM: no key, no --llm).
    let files: Vec<_> = std::fs::read_dir(logs.join("P01"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(files, ["preflight.jsonl"]);
    let text = std::fs::read_to_string(logs.join("P01").join("preflight.jsonl")).unwrap();
    let record: lams::study::preflight::PreflightRecord =
        serde_json::from_str(text.lines().next().unwrap()).unwrap();
    use lams::study::preflight::{Item, Outcome};
    assert_eq!(record.outcome, Outcome::Failed);
    assert!(record.failed.contains(&Item::Arm), "{record:?}");
    let arm = record.checks.iter().find(|c| c.item == Item::Arm).unwrap();
    assert!(arm.detail.contains("6.0 cm"), "{}", arm.detail);
}

/// What the study screen does while h is held, on each preset's interface: every ROS arm
/// reports the measured pose homing steers by and takes its twists, and arrives at the start
/// pose (with the gripper open, where the interface has a gripper).
#[test]
fn homing_brings_the_arm_of_every_ros_preset_to_the_start_pose() {
    let task = Task::load("water-pouring", None).unwrap();
    let mut away = task.start.to_kinova();
    away[0] -= 2.0;
    away[1] += 1.5;
    away[5] += 4.0;
    for preset in ["moveit_servo", "ros2_kortex", "ros_kortex"] {
        let fake = FakeRosbridge::start(preset, away);
        let mut config = Config::default();
        config.arm = ArmKind::Ros;
        config.ros = fake.config();
        let mut arm = lams::runtime::connect_arm(&config, &task).expect("connects to the fake");
        let mut home = HomeArm {
            arm: &mut arm,
            target: task.start,
            gripper: task.start_gripper,
            homing: Homing::default(),
        };
        let mut key = HomeKey::new(&config.keyboard);
        let t0 = Instant::now();
        let mut line = String::new();
        // h held (its key repeats every 50 ms), one control period every 20 ms.
        while t0.elapsed() < Duration::from_secs(30) && line != "at the start pose" {
            let now = t0.elapsed();
            if now.as_millis() % 50 < 20 {
                key.key(KeyEventKind::Press, now);
            }
            line = key.step(&mut home, now);
            std::thread::sleep(ms(20));
        }
        assert_eq!(line, "at the start pose", "{preset}");
        let state = home.arm.poll(t0.elapsed()).unwrap();
        assert!(Homing::default().arrived(&state.pose, state.gripper, &task.start, 0.0));
        // Let go: it stops there.
        key.release();
        key.step(&mut home, t0.elapsed());
        let at = fake.state().arm_state();
        assert!(
            at.pose.distance_cm(&task.start) < 0.6 && at.pose.angle_to_deg(&task.start) < 1.2,
            "{preset}: {:?}",
            at.pose.to_kinova()
        );
        assert!(
            fake.wait_for(Duration::from_secs(5), |s| s.arm_state().twist.is_zero()),
            "{preset}: stopped"
        );
    }
}
