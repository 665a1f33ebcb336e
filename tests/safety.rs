//! The safety layer's rules, one by one, in virtual time over the simulated arm: watchdog,
//! speed clamps, the workspace box on the predicted position, the dead-man button, the
//! latching e-stop, and link loss. Plus a whole session driven through it.

use lams::arm::safety::{Intervention, Safe, SafetyConfig};
use lams::arm::sim::{SimArm, SimConfig, Workspace};
use lams::arm::{ArmBackend, ArmCommand, ArmError, ArmState};
use lams::core::{Pose, Stick, Time, Twist};
use nalgebra::Vector3;
use std::time::Duration;

/// The simulated arm, recording every command it receives, with a switch that cuts its link.
struct Recorder {
    arm: SimArm,
    sent: Vec<ArmCommand>,
    link_down: Option<String>,
}

impl ArmBackend for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn send(&mut self, command: &ArmCommand) -> Result<(), ArmError> {
        self.sent.push(*command);
        if let Some(r) = &self.link_down {
            return Err(ArmError::LinkLost(r.clone()));
        }
        self.arm.send(command)
    }
    fn poll(&mut self, now: Time) -> Result<ArmState, ArmError> {
        if let Some(r) = &self.link_down {
            return Err(ArmError::LinkLost(r.clone()));
        }
        self.arm.poll(now)
    }
}

const START: [f64; 6] = [40.0, 35.0, 20.0, 180.0, 0.0, 90.0];

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn rig_at(config: SafetyConfig, start: [f64; 6]) -> Safe<Recorder> {
    let arm = SimArm::new(SimConfig::default(), Pose::from_kinova(start), 0.5);
    let mut safe = Safe::new(
        Recorder {
            arm,
            sent: vec![],
            link_down: None,
        },
        config,
    )
    .expect("a valid config");
    safe.poll(Duration::ZERO).unwrap();
    safe
}

fn rig(config: SafetyConfig) -> Safe<Recorder> {
    rig_at(config, START)
}

fn linear(x: f64, y: f64, z: f64) -> Twist {
    Twist {
        linear: Vector3::new(x, y, z),
        ..Twist::ZERO
    }
}

fn mv(t: Twist) -> ArmCommand {
    ArmCommand::Move(t)
}

fn last_move(s: &Safe<Recorder>) -> Twist {
    s.inner()
        .sent
        .iter()
        .rev()
        .find_map(|c| match c {
            ArmCommand::Move(t) => Some(*t),
            _ => None,
        })
        .expect("a Move was forwarded")
}

#[test]
fn the_watchdog_stops_motion_not_renewed_within_its_period() {
    let mut s = rig(SafetyConfig::default());
    let up = linear(0.0, 0.0, 0.05);
    s.send(&mv(up)).unwrap();
    // Renewed every 20 ms: it keeps moving.
    for i in 1..=10 {
        s.poll(ms(20 * i)).unwrap();
        s.send(&mv(up)).unwrap();
    }
    let before = s.inner().sent.len();
    // Silence from 200 ms on: still within the period at 300 ms ...
    s.poll(ms(300)).unwrap();
    assert_eq!(s.inner().sent.len(), before);
    // ... stopped on the first poll past it: a zero twist, then Stop.
    s.poll(ms(301)).unwrap();
    assert_eq!(
        &s.inner().sent[before..],
        &[mv(Twist::ZERO), ArmCommand::Stop]
    );
    assert_eq!(
        s.status().last_intervention,
        Some((ms(301), Intervention::Watchdog))
    );
    // The arm stays where it is afterwards.
    let a = s.poll(ms(400)).unwrap().pose;
    let b = s.poll(ms(2000)).unwrap().pose;
    assert_eq!(a, b);
    // And nothing more is sent while still.
    assert_eq!(s.inner().sent.len(), before + 2);
}

#[test]
fn speeds_are_scaled_down_to_their_limits_keeping_direction() {
    let mut s = rig(SafetyConfig::default());
    s.send(&mv(linear(0.3, -0.4, 0.0))).unwrap();
    let t = last_move(&s);
    assert!((t.linear.norm() - 0.15).abs() < 1e-12);
    assert!((t.linear.x / t.linear.y - 0.3 / -0.4).abs() < 1e-12);
    assert_eq!(
        s.status().last_intervention.map(|l| l.1),
        Some(Intervention::Clamped)
    );
    s.send(&mv(Twist {
        angular: Vector3::new(0.0, 0.0, 100.0),
        gripper: -3.0,
        ..Twist::ZERO
    }))
    .unwrap();
    let t = last_move(&s);
    assert_eq!(t.angular.z, 30.0);
    assert_eq!(t.gripper, -1.0);
    // Within the limits, a command passes untouched.
    let ok = linear(0.08, 0.0, 0.0);
    s.send(&mv(ok)).unwrap();
    assert_eq!(last_move(&s), ok);
}

#[test]
fn a_non_finite_twist_is_refused_and_stops_the_arm() {
    let mut s = rig(SafetyConfig::default());
    s.send(&mv(linear(0.05, 0.0, 0.0))).unwrap();
    let e = s.send(&mv(linear(f64::NAN, 0.0, 0.0))).unwrap_err();
    assert!(matches!(e, ArmError::Refused(_)), "{e}");
    assert_eq!(
        &s.inner().sent[s.inner().sent.len() - 2..],
        &[mv(Twist::ZERO), ArmCommand::Stop]
    );
}

#[test]
fn motion_that_would_leave_the_box_is_cut_on_the_predicted_position() {
    // 1 cm under the ceiling (80 cm); 200 ms lookahead.
    let mut s = rig_at(SafetyConfig::default(), [40.0, 0.0, 79.0, 180.0, 0.0, 90.0]);
    // Up at 8 cm/s would reach 80.6 cm in 200 ms: cut to the speed that just reaches 80.
    s.send(&mv(linear(0.02, 0.0, 0.08))).unwrap();
    let t = last_move(&s);
    assert!((t.linear.z - 0.05).abs() < 1e-9, "{:?}", t.linear);
    assert_eq!(t.linear.x, 0.02, "the component that stays in is kept");
    assert_eq!(
        s.status().last_intervention.map(|l| l.1),
        Some(Intervention::Workspace([false, false, true]))
    );
    // Down is away from the wall: untouched.
    s.send(&mv(linear(0.0, 0.0, -0.08))).unwrap();
    assert_eq!(last_move(&s).linear.z, -0.08);

    // Outside the box already (the sim's box is larger): only motion back in is allowed.
    let config = SafetyConfig {
        workspace: Workspace {
            min_cm: [15.0, -50.0, 1.0],
            max_cm: [100.0, 60.0, 30.0],
        },
        ..SafetyConfig::default()
    };
    let mut s = rig_at(config, [40.0, 0.0, 50.0, 180.0, 0.0, 90.0]);
    s.send(&mv(linear(0.0, 0.0, 0.05))).unwrap();
    assert_eq!(last_move(&s).linear.z, 0.0);
    s.send(&mv(linear(0.0, 0.0, -0.05))).unwrap();
    assert_eq!(last_move(&s).linear.z, -0.05);
}

#[test]
fn a_held_push_towards_a_wall_never_carries_the_arm_out() {
    let config = SafetyConfig {
        workspace: Workspace {
            min_cm: [15.0, -50.0, 1.0],
            max_cm: [100.0, 60.0, 50.0],
        },
        ..SafetyConfig::default()
    };
    let mut s = rig_at(config, [40.0, 0.0, 40.0, 180.0, 0.0, 90.0]);
    let up = linear(0.0, 0.0, 0.1);
    let mut top: f64 = 0.0;
    for i in 1..=500 {
        let st = s.poll(ms(20 * i)).unwrap();
        top = top.max(st.pose.position_cm().z);
        s.send(&mv(up)).unwrap();
    }
    assert!(top <= 50.0 + 1e-9, "reached {top} cm");
    assert!(top > 49.0, "and got close to the wall: {top} cm");
}

#[test]
fn without_the_dead_man_button_nothing_moves() {
    let mut s = rig(SafetyConfig {
        deadman: true,
        ..SafetyConfig::default()
    });
    let up = linear(0.0, 0.0, 0.05);
    let e = s.send(&mv(up)).unwrap_err();
    assert_eq!(e, ArmError::Refused("dead-man button not held".into()));
    assert!(s.inner().sent.is_empty());
    s.set_deadman(true);
    s.send(&mv(up)).unwrap();
    assert_eq!(last_move(&s), up);
    // Releasing it stops the arm at once, without waiting for the next command.
    let n = s.inner().sent.len();
    s.set_deadman(false);
    assert_eq!(&s.inner().sent[n..], &[mv(Twist::ZERO), ArmCommand::Stop]);
    assert_eq!(s.status().deadman_held, Some(false));
    assert!(s.send(&mv(up)).is_err());
    // Without the option the button is not needed.
    let mut free = rig(SafetyConfig::default());
    free.send(&mv(up)).unwrap();
    assert_eq!(free.status().deadman_held, None);
}

#[test]
fn the_e_stop_passes_at_once_and_latches_until_faults_are_cleared() {
    let mut s = rig(SafetyConfig::default());
    let up = linear(0.0, 0.0, 0.05);
    s.send(&mv(up)).unwrap();
    s.send(&ArmCommand::EmergencyStop).unwrap();
    assert_eq!(s.inner().sent.last(), Some(&ArmCommand::EmergencyStop));
    let n = s.inner().sent.len();
    let e = s.send(&mv(up)).unwrap_err();
    assert!(e.to_string().contains("emergency stop"), "{e}");
    assert_eq!(
        s.inner().sent.len(),
        n,
        "the refused Move never reached the arm"
    );
    // Stopping stays possible.
    s.send(&mv(Twist::ZERO)).unwrap();
    s.send(&ArmCommand::Stop).unwrap();
    assert!(s.status().estop_latched);
    let a = s.poll(ms(500)).unwrap();
    assert!(a.faults.iter().any(|f| f.contains("emergency")));
    s.send(&ArmCommand::ClearFaults).unwrap();
    s.send(&mv(up)).unwrap();
    assert_eq!(last_move(&s), up);
}

#[test]
fn the_e_stop_passes_whatever_else_is_wrong() {
    // No dead-man held, link down, no pose: the e-stop still reaches the backend.
    let mut s = rig(SafetyConfig {
        deadman: true,
        ..SafetyConfig::default()
    });
    s.inner_mut().link_down = Some("cable".into());
    assert!(s.poll(ms(20)).is_err());
    let r = s.send(&ArmCommand::EmergencyStop);
    assert_eq!(s.inner().sent.last(), Some(&ArmCommand::EmergencyStop));
    assert!(matches!(r, Err(ArmError::LinkLost(_))));
    assert!(
        s.status().estop_latched,
        "latched even though the send failed"
    );
    // Back up: still latched.
    s.inner_mut().link_down = None;
    s.poll(ms(40)).unwrap();
    s.set_deadman(true);
    assert!(s.send(&mv(linear(0.0, 0.0, 0.05))).is_err());
}

#[test]
fn a_lost_link_stops_and_motion_resumes_only_on_a_new_command() {
    let mut s = rig(SafetyConfig::default());
    let up = linear(0.0, 0.0, 0.05);
    s.send(&mv(up)).unwrap();
    s.poll(ms(20)).unwrap();
    s.inner_mut().link_down = Some("cable pulled".into());
    let n = s.inner().sent.len();
    let e = s.poll(ms(40)).unwrap_err();
    assert_eq!(e, ArmError::LinkLost("cable pulled".into()));
    // It tried to stop the arm.
    assert_eq!(&s.inner().sent[n..], &[mv(Twist::ZERO), ArmCommand::Stop]);
    assert!(!s.status().link_up);
    // Motion while down is refused without reaching the backend.
    let n = s.inner().sent.len();
    assert!(matches!(s.send(&mv(up)), Err(ArmError::LinkLost(_))));
    assert_eq!(s.inner().sent.len(), n);
    // The link comes back; the arm had executed the stop (the recorder's sim got it when the
    // link returned here: emulate the backend's stop-after-reconnect).
    s.inner_mut().link_down = None;
    s.inner_mut().arm.send(&ArmCommand::Stop).unwrap();
    let a = s.poll(ms(60)).unwrap().pose;
    let b = s.poll(ms(1000)).unwrap().pose;
    assert_eq!(
        a, b,
        "the arm does not move by itself after the link is back"
    );
    assert_eq!(s.inner().sent.len(), n, "nothing replayed");
    // A new command moves it.
    s.send(&mv(up)).unwrap();
    let c = s.poll(ms(1060)).unwrap().pose;
    assert!(c.position_cm().z > b.position_cm().z);
}

#[test]
fn no_motion_before_the_arm_has_reported_its_pose() {
    let arm = SimArm::new(SimConfig::default(), Pose::from_kinova(START), 0.5);
    let mut s = Safe::new(
        Recorder {
            arm,
            sent: vec![],
            link_down: None,
        },
        SafetyConfig::default(),
    )
    .unwrap();
    let e = s.send(&mv(linear(0.0, 0.0, 0.05))).unwrap_err();
    assert!(e.to_string().contains("pose is not known"), "{e}");
    s.poll(Duration::ZERO).unwrap();
    s.send(&mv(linear(0.0, 0.0, 0.05))).unwrap();
}

/// A Manual water-pouring trial on the simulated Gen3 under the safety layer with `safety`,
/// started, one control period in.
fn manual_trial_under(safety: SafetyConfig) -> lams::sim::lockstep::Lockstep {
    use lams::core::task::Task;
    use lams::session::{Event, Method, Session, Setup, methods};
    use lams::store::config::Config;

    let config = Config::default();
    let task = Task::load("water-pouring", None).unwrap();
    let arm = SimArm::new(SimConfig::default(), task.start, task.start_gripper);
    let setup = Setup {
        trial: Some(1),
        ..Setup::new(task, 0, &config)
    };
    let session = Session::new(
        setup,
        methods::method(Method::Manual, &Default::default()).unwrap(),
    )
    .unwrap();
    let safe: Box<dyn ArmBackend> = Box::new(Safe::new(arm, safety).unwrap());
    let mut rig = lams::sim::lockstep::Lockstep::new(session, safe, config.control.rate_hz);
    rig.send(Event::Start);
    rig.advance(ms(20));
    rig
}

#[test]
fn a_whole_session_runs_through_the_layer() {
    use lams::session::InputSource;

    let mut rig = manual_trial_under(SafetyConfig::default());
    let p0 = rig.session.arm_state().unwrap().pose.position_cm();
    // Manual's start mode: up moves forward. Hold it half a second, then let go.
    rig.hold(InputSource::Gamepad, Stick::new(0.0, 1.0), ms(500));
    rig.hold(InputSource::Gamepad, Stick::NEUTRAL, ms(200));
    let p = rig.session.arm_state().unwrap().pose.position_cm();
    assert!(
        rig.io
            .logs
            .iter()
            .all(|l| !format!("{l:?}").contains("refused"))
    );
    assert!((p.z - p0.z).abs() < 1e-9);
    assert!(p.x > p0.x + 3.0, "moved forward under the layer: {p:?}");
    // And then stands still.
    rig.advance(ms(1000));
    assert_eq!(rig.session.arm_state().unwrap().pose.position_cm(), p);
}

#[test]
fn a_config_that_would_disable_a_rule_is_refused() {
    let arm = || SimArm::new(SimConfig::default(), Pose::from_kinova(START), 0.5);
    for bad in [
        SafetyConfig {
            max_linear: f64::NAN,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            max_angular: 0.0,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            watchdog_ms: 0,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            workspace: Workspace {
                min_cm: [0.0; 3],
                max_cm: [0.0; 3],
            },
            ..SafetyConfig::default()
        },
    ] {
        let e = Safe::new(arm(), bad).err().expect("refused");
        assert!(
            e.to_string()
                .starts_with("invalid safety configuration: safety."),
            "{e}"
        );
    }
    // The defaults parse from an empty table and are valid.
    let c: SafetyConfig = toml::from_str("").unwrap();
    assert_eq!(c, SafetyConfig::default());
    assert!(toml::from_str::<SafetyConfig>("watchdog = 5").is_err());
}

#[test]
fn the_dead_man_goes_through_the_session_and_letting_it_go_stops_the_arm() {
    use lams::session::{Effect, Event, InputSource};

    let mut rig = manual_trial_under(SafetyConfig {
        deadman: true,
        ..SafetyConfig::default()
    });
    let pad = InputSource::Gamepad;
    let up = Stick::new(0.0, 1.0);
    // Held: the stick drives the arm.
    let fx = rig.session.handle(Event::Deadman(pad, true));
    assert_eq!(fx, vec![Effect::Deadman(true)]);
    rig.send(Event::Deadman(pad, true));
    rig.hold(pad, up, ms(300));
    assert!(rig.session.is_moving());
    let p = rig.session.arm_state().unwrap().pose.position_cm();
    // Let go mid-push: the safety layer hears it from the session and stops the arm there, and
    // the session ends the motion (zero twist and Stop) and waits for the stick's neutral.
    rig.send(Event::Deadman(pad, false));
    rig.hold(pad, up, ms(200));
    assert!(!rig.session.is_moving());
    let stopped = rig.session.arm_state().unwrap().pose.position_cm();
    assert!((stopped.x - p.x).abs() < 0.5, "{p:?} then {stopped:?}");
    rig.hold(pad, up, ms(500));
    assert_eq!(rig.session.arm_state().unwrap().pose.position_cm(), stopped);
    let refused = rig
        .io
        .logs
        .iter()
        .any(|l| format!("{l:?}").contains("dead-man"));
    assert!(refused, "the screen says why: {:?}", rig.io.logs);

    // A gamepad lost with its dead-man held lets go of it.
    rig.send(Event::Deadman(pad, true));
    let fx = rig
        .session
        .handle(Event::InputLost(pad, "Xbox Controller".into()));
    assert!(fx.contains(&Effect::Deadman(false)), "{fx:?}");
}
