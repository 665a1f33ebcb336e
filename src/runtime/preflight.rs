//! The pre-flight check's measuring, for `lams study run`: where the arm is against the start
//! pose, one test prediction from the LLM, a probe file and the free space in the log folder,
//! the consoles' socket. Each gives what `study::preflight` turns into a check.

use super::attach::Server;
use crate::arm::ArmBackend;
use crate::core::Pose;
use crate::core::homing::Homing;
use crate::core::prompt::Prompt;
use crate::llm::LlmClient;
use crate::study::preflight::{self, ArmReading, Check, TestAnswer};
use std::path::Path;
use std::time::Duration;

/// Where `arm` is against `target` (and the gripper against `gripper`), as homing counts
/// arrival; an arm that cannot be read is unreachable.
pub fn arm_reading(
    arm: &mut dyn ArmBackend,
    target: &Pose,
    gripper: f64,
    homing: &Homing,
    now: Duration,
) -> ArmReading {
    match arm.poll(now) {
        Err(e) => ArmReading::Unreachable(e.to_string()),
        Ok(state) => ArmReading::At {
            cm: state.pose.distance_cm(target),
            deg: state.pose.angle_to_deg(target),
            arrived: homing.arrived(&state.pose, state.gripper, target, gripper),
        },
    }
}

/// One test prediction of `prompt` from `client`: its latency and how many groups came with
/// token probabilities; the error's words when there is none.
pub fn test_prediction(client: &LlmClient, prompt: &Prompt) -> Result<TestAnswer, String> {
    let rt = super::current_thread().map_err(|e| e.to_string())?;
    let p = rt
        .block_on(crate::llm::predict::predict(client, prompt))
        .map_err(|e| e.to_string())?;
    Ok(TestAnswer {
        latency_ms: p.latency.as_millis() as u64,
        with_probabilities: p.distributions.iter().filter(|d| d.is_some()).count(),
        errors: p.errors.iter().flatten().cloned().collect(),
    })
}

/// The LLM's check: `client`'s server and model, and one test prediction of `prompt`.
pub fn llm(client: &LlmClient, prompt: &Prompt) -> Check {
    let c = client.config();
    preflight::llm(&c.base_url, &c.model, &test_prediction(client, prompt))
}

/// The log folder's check: made if missing, a probe file written and removed in it, and its
/// free space (from `df`, where there is one).
pub fn logs(folder: &Path) -> Check {
    let writable = std::fs::create_dir_all(folder)
        .and_then(|()| {
            tempfile::Builder::new()
                .prefix(".lams-preflight")
                .tempfile_in(folder)
                .and_then(|mut f| {
                    use std::io::Write;
                    f.write_all(b"lams\n")?;
                    f.as_file().sync_data()
                })
        })
        .map_err(|e| e.to_string());
    preflight::logs(folder, &writable, free_mib(folder))
}

/// The free space of the file system of `folder` in MiB, from `df -Pk`.
fn free_mib(folder: &Path) -> Option<u64> {
    let out = std::process::Command::new("df")
        .arg("-Pk")
        .arg(folder)
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // The header, then one line: file system, blocks, used, available, …
    let kib: u64 = text
        .lines()
        .nth(1)?
        .split_whitespace()
        .nth(3)?
        .parse()
        .ok()?;
    Some(kib / 1024)
}

/// The consoles' check: the socket of `server` is there (none asked for with `--no-attach`).
pub fn consoles(server: Option<&Server>) -> Check {
    match server {
        None => preflight::consoles(&Ok(None)),
        Some(s) => {
            let socket = s.socket();
            let found = if socket.exists() {
                Ok(Some(socket.as_path()))
            } else {
                Err(format!("{} is gone", socket.display()))
            };
            preflight::consoles(&found)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::sim::{SimArm, SimConfig};

    #[test]
    fn a_far_away_arm_fails_and_one_at_the_start_passes() {
        let start = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let away = Pose::from_kinova([50.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let mut far = SimArm::new(SimConfig::default(), away, 0.0);
        let r = arm_reading(&mut far, &start, 0.0, &Homing::default(), Duration::ZERO);
        let check = preflight::arm(&r);
        assert!(!check.ok, "{check:?}");
        assert!(check.detail.contains("20.0 cm"), "{}", check.detail);
        let mut home = SimArm::new(SimConfig::default(), start, 0.0);
        let r = arm_reading(&mut home, &start, 0.0, &Homing::default(), Duration::ZERO);
        assert!(preflight::arm(&r).ok);
    }

    #[test]
    fn an_unwritable_log_folder_fails() {
        let dir = tempfile::tempdir().unwrap();
        assert!(logs(dir.path()).ok, "{:?}", logs(dir.path()));
        // A file where the folder should be: nothing can be written under it (as root too).
        let file = dir.path().join("not-a-folder");
        std::fs::write(&file, "x").unwrap();
        let check = logs(&file.join("sessions"));
        assert!(!check.ok, "{check:?}");
        assert!(check.detail.contains("not writable"), "{}", check.detail);
        // No probe file is left behind.
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1);
    }
}
