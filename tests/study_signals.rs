//! Every screen of `lams study run` ends cleanly when the terminal goes away: on SIGHUP, on
//! SIGTERM, and when the terminal itself is gone (its pseudo-terminal's other end closed),
//! within a second, keeping what was answered and letting go of the consoles' socket, so the
//! same command resumes. Each screen is reached after a trial has run in the process (a trial's
//! runtime installs signal handlers that outlive it): the study screen between trials, the
//! questionnaire (one answer given), and the "study is complete" screen.
//!
//! On util-linux's `script` (a pseudo-terminal), in real time: every wait is a condition polled
//! with a generous deadline, but the ending itself must come within a second.

mod support;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin};
use std::time::{Duration, Instant};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// How the terminal goes away.
#[derive(Debug, Clone, Copy)]
enum Gone {
    Hangup,
    Terminate,
    /// The terminal program dies: the pseudo-terminal's other end closes.
    Terminal,
}

/// The screen it goes away on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum At {
    StudyScreen,
    Questionnaire,
    Complete,
}

struct Run {
    _home: tempfile::TempDir,
    script: Child,
    keys: ChildStdin,
    logs: PathBuf,
    socket: PathBuf,
    /// lams' process, once known.
    lams: Option<u32>,
}

/// Nothing is left running, whatever the test's outcome.
impl Drop for Run {
    fn drop(&mut self) {
        if let Some(pid) = self.lams.filter(|p| !ended(*p)) {
            let _ = std::process::Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
        }
        let _ = self.script.kill();
        let _ = self.script.wait();
    }
}

/// `lams study run` on a pseudo-terminal, with its consoles' socket under a private
/// XDG_RUNTIME_DIR: two trials of manual and Grouped Mapping on water-pouring, then the
/// questionnaire.
fn start() -> Run {
    let home = tempfile::tempdir().unwrap();
    let run = home.path().join("run");
    std::fs::create_dir(&run).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o700)).unwrap();
    let logs = home.path().join("logs");
    let line = format!(
        "stty cols 100 rows 30; exec '{}' study run --participant P01 --tasks water-pouring \
         --methods manual,grouped --trials 1 --participants 2 --log-dir '{}'",
        env!("CARGO_BIN_EXE_lams"),
        logs.display()
    );
    let mut script = std::process::Command::new("script");
    script.args(["-qfec", &line, "/dev/null"]).env_clear();
    for (k, v) in support::lams(home.path()).get_envs() {
        if let Some(v) = v {
            script.env(k, v);
        }
    }
    let mut script = script
        .env("TERM", "xterm")
        .env("XDG_RUNTIME_DIR", &run)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("util-linux's script(1) gives lams a terminal");
    let keys = script.stdin.take().unwrap();
    Run {
        socket: run.join("lams/lams.sock"),
        _home: home,
        script,
        keys,
        logs,
        lams: None,
    }
}

fn send(keys: &mut ChildStdin, bytes: &[u8]) {
    keys.write_all(bytes).unwrap();
    keys.flush().unwrap();
    std::thread::sleep(ms(400));
}

/// Files under `dir` whose text contains `needle`.
fn files_with(dir: &Path, needle: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_with(&p, needle));
        } else if std::fs::read_to_string(&p).is_ok_and(|t| t.contains(needle)) {
            out.push(p);
        }
    }
    out
}

fn wait_until(max: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < max {
        if cond() {
            return true;
        }
        std::thread::sleep(ms(50));
    }
    cond()
}

/// lams' process id: `script`'s child.
fn lams_pid(script: u32) -> u32 {
    let mut pid = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            pid = std::fs::read_to_string(format!("/proc/{script}/task/{script}/children"))
                .ok()
                .and_then(|c| c.split_whitespace().next()?.parse().ok());
            pid.is_some()
        }),
        "lams started under script"
    );
    pid.unwrap()
}

/// Whether process `pid` has ended (gone, or a zombie waiting for its parent).
fn ended(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('Z') || rest.starts_with('X')),
    }
}

fn signal(pid: u32, sig: &str) {
    let status = std::process::Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill {sig} {pid}");
}

/// A trial run through: start it (Enter), begin (t), end (t), back on the study screen.
fn run_trial(r: &mut Run, n: usize) {
    send(&mut r.keys, b"\r");
    // The trial's log is made (its header) when the trial's screen comes up.
    assert!(
        wait_until(Duration::from_secs(20), || files_with(
            &r.logs,
            "\"method\""
        )
        .len()
            == n),
        "trial {n} is up"
    );
    std::thread::sleep(ms(800));
    send(&mut r.keys, b"t");
    send(&mut r.keys, b"t");
    assert!(
        wait_until(Duration::from_secs(20), || files_with(&r.logs, "trial-end")
            .len()
            == n),
        "trial {n} ended"
    );
    std::thread::sleep(ms(800));
}

fn ends_cleanly(at: At, gone: Gone) {
    let mut r = start();
    let pid = lams_pid(r.script.id());
    r.lams = Some(pid);
    assert!(
        wait_until(Duration::from_secs(20), || r.socket.exists()),
        "the consoles' socket is up"
    );
    // The study screen takes the terminal (keys typed before are dropped).
    std::thread::sleep(ms(1500));
    run_trial(&mut r, 1);
    if at != At::StudyScreen {
        run_trial(&mut r, 2);
        // The questionnaire: the first question answered.
        send(&mut r.keys, b"\r");
        assert!(
            wait_until(Duration::from_secs(10), || !files_with(
                &r.logs,
                "\"question\":1"
            )
            .is_empty()),
            "the first answer is on disk"
        );
    }
    if at == At::Complete {
        for _ in 0..6 {
            send(&mut r.keys, b"\r");
        }
        assert!(
            wait_until(Duration::from_secs(10), || !files_with(
                &r.logs,
                "questionnaire-end"
            )
            .is_empty()),
            "the questionnaire is complete"
        );
        std::thread::sleep(ms(500));
    }
    assert!(
        !ended(pid),
        "{at:?}: lams still runs before the terminal goes"
    );
    let t0 = Instant::now();
    match gone {
        Gone::Hangup => signal(pid, "-HUP"),
        Gone::Terminate => signal(pid, "-TERM"),
        Gone::Terminal => signal(r.script.id(), "-KILL"),
    }
    let done = wait_until(ms(1000), || ended(pid));
    let took = t0.elapsed();
    assert!(done, "{at:?}, {gone:?}: lams did not end within a second");
    assert!(took < ms(1100), "{at:?}, {gone:?}: {took:?}");
    assert!(
        !r.socket.exists(),
        "{at:?}, {gone:?}: the socket is let go, so the same command resumes"
    );
    if at != At::StudyScreen {
        assert!(
            !files_with(&r.logs, "\"question\":1").is_empty(),
            "{at:?}, {gone:?}: the answer is kept"
        );
    }
}

#[test]
fn the_study_screen_ends_on_sighup() {
    ends_cleanly(At::StudyScreen, Gone::Hangup);
}

#[test]
fn the_study_screen_ends_on_sigterm() {
    ends_cleanly(At::StudyScreen, Gone::Terminate);
}

#[test]
fn the_study_screen_ends_when_the_terminal_is_gone() {
    ends_cleanly(At::StudyScreen, Gone::Terminal);
}

#[test]
fn the_questionnaire_ends_on_sighup_keeping_the_answer() {
    ends_cleanly(At::Questionnaire, Gone::Hangup);
}

#[test]
fn the_questionnaire_ends_on_sigterm_keeping_the_answer() {
    ends_cleanly(At::Questionnaire, Gone::Terminate);
}

#[test]
fn the_questionnaire_ends_when_the_terminal_is_gone() {
    ends_cleanly(At::Questionnaire, Gone::Terminal);
}

#[test]
fn the_complete_screen_ends_on_sighup() {
    ends_cleanly(At::Complete, Gone::Hangup);
}

#[test]
fn the_complete_screen_ends_on_sigterm() {
    ends_cleanly(At::Complete, Gone::Terminate);
}

#[test]
fn the_complete_screen_ends_when_the_terminal_is_gone() {
    ends_cleanly(At::Complete, Gone::Terminal);
}
