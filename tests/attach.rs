//! Two screens, one session: a session in this test process with experimenter consoles
//! attached over a real Unix socket. Commands from a console reach the session (a rule edit is
//! in the next prompt to the mock LLM server), the participant's rendered view stays blind and
//! unchanged while a console edits rules, an e-stop from a console stops the arm within the
//! watchdog period, a console that vanishes (mid-message, or a process killed with SIGKILL) or
//! sends something malformed or too large is closed alone and the trial goes on; a second
//! session on a socket, and a socket or directory that is not private, are refused; `lams run
//! --headless` serves consoles as the terminal does. Both screens are drawn on a
//! `TestBackend` from the same app, and snapshotted.

mod support;

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use lams::core::learning::Learning;
use lams::core::{Direction, Stick};
use lams::llm::{LlmClient, LlmConfig, NoLlm};
use lams::runtime::attach::console::{self, Console, Heard, Link};
use lams::runtime::attach::place::{Access, PlaceError, check, current_user};
use lams::runtime::attach::wire::{self, MAX_TO_SESSION, ToConsole};
use lams::runtime::attach::{ConsoleCommand, Place, Screen, Screens, Server, Snapshot, StudyStep};
use lams::runtime::engine::{Engine, EngineOptions};
use lams::runtime::headless;
use lams::session::Event;
use lams::session::methods::{Method, MethodSetup};
use lams::session::view::{Audience, MotionState};
use lams::store::config::Keyboard;
use lams::store::learning;
use lams::tui::Theme;
use lams::tui::app::App;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use support::engine::push;
use support::mock_llm::{
    MockServer, TRANSLATE_ANSWER, is_mode_request, messages, mode_answer, ok, text_answer,
};
use tokio::io::AsyncWriteExt;
use tokio::net::unix::OwnedWriteHalf;

const RATE: f64 = 50.0;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn ch(c: char) -> KeyEvent {
    KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
}

fn press(code: KeyCode) -> KeyEvent {
    KeyEvent::new(code, KeyModifiers::NONE)
}

/// A private place for the socket in a temp dir of its own.
fn place() -> (tempfile::TempDir, Place) {
    let dir = tempfile::tempdir().unwrap();
    let place = Place::in_dir(dir.path().join("lams"), "test").unwrap();
    (dir, place)
}

fn llm(base_url: String) -> Result<LlmClient, NoLlm> {
    LlmClient::new(LlmConfig {
        base_url,
        model: "test-model".into(),
        connect_timeout: ms(300),
        request_timeout: ms(600),
        max_retries: 0,
        ..LlmConfig::default()
    })
    .map_err(NoLlm::settings)
}

type Answers = tokio::sync::mpsc::UnboundedReceiver<Event>;

/// A started session that serves consoles: the socket's place (in a temp dir), its server,
/// and the engine of `options` on water pouring.
struct Served {
    /// Kept for the session's life.
    _dir: tempfile::TempDir,
    place: Place,
    server: Server,
    engine: Engine,
    answers: Answers,
}

fn served(options: EngineOptions) -> Served {
    let (dir, place) = place();
    let server = Server::start(place.clone()).unwrap();
    let (mut engine, answers) = Engine::new(options).unwrap();
    engine.feed(Event::Start);
    Served {
        _dir: dir,
        place,
        server,
        engine,
        answers,
    }
}

/// Manual switching, without an LLM.
fn manual() -> EngineOptions {
    support::engine::options(Method::Manual, Err(NoLlm::settings("none")))
}

/// Both screens of a trial in a study: the participant's app, blind, and `server`.
fn screens(server: Option<&mut Server>) -> Screens<'_> {
    Screens {
        participant: App::new(&Keyboard::default()).with_blind(true),
        log: Some("/data/sessions/P01/water-pouring/lams-trial1.jsonl".into()),
        study: Some("P01 · trial 1 of 8".into()),
        server,
    }
}

/// What a console heard, as it heard it.
#[derive(Default)]
struct Received {
    screens: Vec<(Instant, Screen)>,
    bye: Option<String>,
    closed: bool,
}

type Inbox = Arc<Mutex<Received>>;

impl Received {
    fn trials(&self) -> Vec<&Snapshot> {
        self.screens
            .iter()
            .filter_map(|(_, s)| match s {
                Screen::Trial(t) => Some(t.as_ref()),
                _ => None,
            })
            .collect()
    }
}

/// A console attached to `place`: its command half, and what it hears (read as it comes).
async fn attach(place: &Place) -> (OwnedWriteHalf, Inbox) {
    let Link {
        mut screens,
        commands,
        ..
    } = console::connect(place).await.expect("attached");
    let heard: Inbox = Arc::default();
    let h = heard.clone();
    tokio::spawn(async move {
        loop {
            match console::next(&mut screens).await {
                Ok(Some(Heard::Screen(s))) => h.lock().unwrap().screens.push((Instant::now(), s)),
                Ok(Some(Heard::Bye(reason))) => h.lock().unwrap().bye = Some(reason),
                Ok(None) | Err(_) => break,
            }
        }
        h.lock().unwrap().closed = true;
    });
    (commands, heard)
}

/// Waits (up to 5 s) until `done` holds of what a console heard.
async fn until(heard: &Inbox, done: impl Fn(&Received) -> bool) {
    let t0 = Instant::now();
    while !done(&heard.lock().unwrap()) {
        assert!(t0.elapsed() < Duration::from_secs(5), "waited 5 s in vain");
        tokio::time::sleep(ms(10)).await;
    }
}

/// The screen a console shows, drawn on an 80×24 `TestBackend`.
fn console_text(console: &mut Console, theme: &Theme) -> String {
    let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
    terminal.draw(|f| console.draw(theme, f)).unwrap();
    support::screen_text(terminal.backend().buffer())
}

/// The participant's screen as their terminal draws it now.
fn participant_text(screens: &Screens<'_>, engine: &Engine, theme: &Theme) -> String {
    let mut app = screens.participant.clone();
    let facts = screens.facts(&engine.session);
    let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
    terminal.draw(|f| app.draw(&facts, theme, f)).unwrap();
    support::screen_text(terminal.backend().buffer())
}

const RULE: &str = "Map up to Move up while the gripper is above the cap.";

#[tokio::test]
async fn a_rule_edit_from_a_console_is_in_the_next_prompt_and_the_participant_sees_none_of_it() {
    let llm_server = MockServer::answering(|seen| {
        if is_mode_request(seen) {
            ok(mode_answer(TRANSLATE_ANSWER))
        } else {
            ok(text_answer("1. A rule."))
        }
    })
    .await;
    let mut s = served(support::engine::options(
        Method::Lams,
        llm(llm_server.base_url()),
    ));
    let mut screens = screens(Some(&mut s.server));
    let theme = Theme::default();

    // Two consoles: the first edits the rules in its rule editor at 1.5 s, the second watches.
    let (mut editing, heard_a) = attach(&s.place).await;
    let (_watching, heard_b) = attach(&s.place).await;
    let ha = heard_a.clone();
    let t0 = Instant::now();
    let edit = tokio::spawn(async move {
        until(&ha, |h| !h.trials().is_empty()).await;
        tokio::time::sleep_until((t0 + ms(1500)).into()).await;
        let mut console = Console::new(&Keyboard::default());
        let latest = ha.lock().unwrap().screens.last().unwrap().1.clone();
        console.show(latest);
        let mut sent = Vec::new();
        let keys = [ch('r'), ch('a')]
            .into_iter()
            .chain(RULE.chars().map(ch))
            .chain([press(KeyCode::Enter)]);
        for key in keys {
            let out = console.key(key, Duration::ZERO);
            assert!(!out.detach);
            for c in out.commands {
                sent.push(c.clone());
                console::send(&mut editing, c).await.unwrap();
            }
        }
        let editor = console_text(&mut console, &Theme::default());
        (sent, editor, editing)
    });

    // At rest until 2.4 s; then a push up and a pause, so the LLM is asked again.
    let script = push(2400, 300, 3800, Stick::new(0.0, 1.0));
    let mut participant: Vec<(Duration, String)> = Vec::new();
    headless::run_with_screens(
        &mut s.engine,
        &mut s.answers,
        &mut screens,
        script,
        ms(3800),
        RATE,
        |now, e, s| {
            if now.as_millis() % 100 < 20 {
                participant.push((now, participant_text(s, e, &theme)));
            }
        },
    )
    .await;
    let (sent, editor, _editing) = edit.await.unwrap();

    // The console's app sent the edit as the rule editor made it, and nothing else.
    assert_eq!(sent, vec![ConsoleCommand::SetRules(vec![RULE.to_string()])]);
    assert!(editor.contains("Map up to Move up"), "{editor}");
    // The next prediction carries it.
    let seen = llm_server.seen();
    let last = seen
        .iter()
        .rfind(|s| is_mode_request(s))
        .expect("a prediction after the pause");
    let (system, _) = messages(last);
    assert!(system.contains(&format!("1. {RULE}")), "{system}");
    assert_eq!(
        s.engine.session.editable_rules(),
        Some(vec![RULE.to_string()])
    );

    // Both consoles see the full view, and the rule once it is in.
    for heard in [&heard_a, &heard_b] {
        let h = heard.lock().unwrap();
        let trials = h.trials();
        assert!(trials.len() >= 3, "{} screens", trials.len());
        let last = trials.last().unwrap();
        assert_eq!(last.view.audience, Audience::Experimenter);
        assert_eq!(last.view.method, "lams");
        assert_eq!(last.view.rules, vec![RULE.to_string()]);
        assert_eq!(last.view.study.as_deref(), Some("P01 · trial 1 of 8"));
        assert!(last.participant_blind);
    }

    // The participant's screen is blind throughout, and did not change while the rules were
    // edited (from 1 s, once the task start's highlights faded, until the push at 2.4 s).
    for (_, text) in &participant {
        assert!(text.contains("hidden"), "{text}");
        assert!(!text.contains("lams-trial1"), "{text}");
        assert!(!text.contains(RULE) && !text.contains("Console"), "{text}");
    }
    let quiet: Vec<&String> = participant
        .iter()
        .filter(|(t, _)| *t >= ms(1100) && *t < ms(2400))
        .map(|(_, text)| text)
        .collect();
    assert!(quiet.len() >= 10, "{} frames", quiet.len());
    assert!(
        quiet.windows(2).all(|w| w[0] == w[1]),
        "the participant's screen changed:\n{}\n{}",
        quiet[0],
        quiet.last().unwrap()
    );
}

#[tokio::test]
async fn an_estop_from_a_console_stops_the_arm_within_the_watchdog_period() {
    let mut s = served(manual());
    let mut screens = screens(Some(&mut s.server));
    let (mut commands, heard) = attach(&s.place).await;
    let sent_at: Arc<Mutex<Option<Instant>>> = Arc::default();
    let mark = sent_at.clone();
    tokio::spawn(async move {
        until(&heard, |h| !h.trials().is_empty()).await;
        tokio::time::sleep(ms(600)).await;
        *mark.lock().unwrap() = Some(Instant::now());
        console::send(&mut commands, ConsoleCommand::EStop)
            .await
            .unwrap();
        commands
    });
    // The gamepad pushes left throughout.
    let script = push(100, 2000, 2000, Stick::new(-1.0, 0.0));
    let mut moving_before = false;
    let mut stopped_at: Option<Instant> = None;
    headless::run_with_screens(
        &mut s.engine,
        &mut s.answers,
        &mut screens,
        script,
        ms(1500),
        RATE,
        |_, e, _| {
            let v = e.session.view();
            if sent_at.lock().unwrap().is_none() && v.motion == MotionState::Moving {
                moving_before = true;
            }
            if stopped_at.is_none()
                && v.motion == MotionState::EStop
                && v.faults.iter().any(|f| f.contains("emergency"))
            {
                stopped_at = Some(Instant::now());
            }
        },
    )
    .await;
    assert!(moving_before, "the arm moved before the stop");
    let sent = sent_at.lock().unwrap().expect("the console sent the stop");
    let stopped = stopped_at.expect("the arm reports the e-stop");
    let took = stopped.duration_since(sent);
    assert!(
        took < ms(100),
        "stopped {took:?} after the console's e-stop"
    );
    assert!(!s.engine.session.is_moving());
    assert_eq!(s.engine.session.motion(), MotionState::EStop);
}

/// The console process of the SIGKILL test: with `LAMS_TEST_CONSOLE` naming a socket's
/// directory, it attaches and reads screens until it is killed; run alone, it does nothing.
#[test]
#[ignore = "the console process of a_console_killed_with_sigkill_leaves_the_trial_running"]
fn a_console_process() {
    let Some(dir) = std::env::var_os("LAMS_TEST_CONSOLE") else {
        return;
    };
    let place = Place::in_dir(dir, "test").unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut link = console::connect(&place).await.unwrap();
        while let Ok(Some(_)) = console::next(&mut link.screens).await {}
    });
}

#[tokio::test]
async fn a_console_killed_with_sigkill_or_cut_mid_message_leaves_the_trial_running() {
    let mut s = served(manual());
    let mut screens = screens(Some(&mut s.server));
    // A console in a process of its own, killed once attached.
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["a_console_process", "--exact", "--ignored", "--nocapture"])
        .env("LAMS_TEST_CONSOLE", &s.place.dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // A console that sends half a message and hangs up, at 1 s.
    let (mut cut, _) = attach(&s.place).await;
    tokio::spawn(async move {
        tokio::time::sleep(ms(1000)).await;
        cut.write_all(&1000u32.to_be_bytes()).await.unwrap();
        cut.write_all(b"{\"type\":\"comm").await.unwrap();
        drop(cut);
    });
    // And one that stays.
    let (_stays, heard) = attach(&s.place).await;
    let script = push(100, 3000, 3000, Stick::new(-1.0, 0.0));
    let mut killed_at: Option<Duration> = None;
    let mut poses: Vec<(Duration, f64, MotionState)> = Vec::new();
    headless::run_with_screens(
        &mut s.engine,
        &mut s.answers,
        &mut screens,
        script,
        ms(2500),
        RATE,
        |now, e, s| {
            let attached = s.server.as_deref().map_or(0, Server::attached);
            if killed_at.is_none() && attached == 3 && now > ms(400) {
                child.kill().unwrap();
                killed_at = Some(now);
            }
            let v = e.session.view();
            poses.push((now, v.pose[1], v.motion));
        },
    )
    .await;
    let killed = killed_at.expect("the console process attached");
    let _ = child.wait();
    // The arm kept moving left (y grows) through both losses, without a stop.
    let after: Vec<_> = poses.iter().filter(|(t, ..)| *t > ms(1100)).collect();
    assert!(
        after.iter().all(|(.., m)| *m == MotionState::Moving),
        "{after:?}"
    );
    let first = after.first().unwrap().1;
    let last = after.last().unwrap().1;
    assert!((last - first).abs() > 1.0, "moved from y {first} to {last}");
    assert!(s.engine.session.started() && !s.engine.session.ended());
    assert!(killed < ms(1100), "killed at {killed:?}");
    // The session told the experimenter; the staying console is still served.
    let message = s.engine.session.view().message.unwrap().text;
    assert!(message.contains("left"), "{message}");
    let h = heard.lock().unwrap();
    assert!(!h.closed && h.bye.is_none());
    let late = h
        .screens
        .iter()
        .filter(|(at, _)| at.elapsed() < ms(1000))
        .count();
    assert!(late > 5, "{late} screens in the last second");
}

#[tokio::test]
async fn a_malformed_or_oversized_message_closes_that_console_only() {
    let logs = tempfile::tempdir().unwrap();
    let (log, log_path) = support::engine::session_log(logs.path());
    let mut options = manual();
    options.trial.session_log = Some(log);
    let mut s = served(options);
    let mut screens = screens(Some(&mut s.server));
    let (mut junk, junk_heard) = attach(&s.place).await;
    let (mut big, big_heard) = attach(&s.place).await;
    let (mut good, good_heard) = attach(&s.place).await;
    let console = tokio::spawn(async move {
        tokio::time::sleep(ms(300)).await;
        // Valid JSON, but no message of the protocol; then a length over the limit.
        junk.write_all(&wire::encode(&"the stick", 100).unwrap())
            .await
            .unwrap();
        big.write_all(&(MAX_TO_SESSION as u32 + 1).to_be_bytes())
            .await
            .unwrap();
        until(&junk_heard, |h| h.closed).await;
        until(&big_heard, |h| h.closed).await;
        // The good console's commands still work.
        console::send(&mut good, ConsoleCommand::ResetLayout)
            .await
            .unwrap();
        let (junk, big) = (junk_heard.lock().unwrap(), big_heard.lock().unwrap());
        (junk.bye.clone(), big.bye.clone(), good)
    });
    headless::run_with_screens(
        &mut s.engine,
        &mut s.answers,
        &mut screens,
        vec![],
        ms(1200),
        RATE,
        |_, _, _| {},
    )
    .await;
    let (junk_bye, big_bye, _good) = console.await.unwrap();
    let junk_bye = junk_bye.expect("told why");
    assert!(junk_bye.starts_with("not a lams message"), "{junk_bye}");
    let big_bye = big_bye.expect("told why");
    assert!(big_bye.contains("over the limit"), "{big_bye}");
    // The session log keeps what the status line told.
    drop(s.engine);
    let log = std::fs::read_to_string(log_path).unwrap();
    for told in [
        "Console 1 left: not a lams message",
        "Console 2 left: a message of 262145 bytes is over the limit of 262144",
        "Layout reset",
    ] {
        assert!(log.contains(told), "{told}:\n{log}");
    }
    let good = good_heard.lock().unwrap();
    assert!(!good.closed);
    assert!(!log.contains("trial-end"), "the trial went on");
}

#[tokio::test]
async fn b_on_a_console_turns_the_participants_blind_view_off_and_on() {
    let mut s = served(manual());
    let mut screens = screens(Some(&mut s.server));
    let (mut commands, heard) = attach(&s.place).await;
    let h = heard.clone();
    // The console keeps its connection (it is handed back), as a console does.
    let toggle = tokio::spawn(async move {
        until(&h, |h| !h.trials().is_empty()).await;
        let mut console = Console::new(&Keyboard::default());
        console.show(h.lock().unwrap().screens.last().unwrap().1.clone());
        let out = console.key(ch('b'), Duration::ZERO);
        assert_eq!(out.commands, vec![ConsoleCommand::ToggleBlind]);
        // The console's own view stays the full one.
        assert!(console_text(&mut console, &Theme::default()).contains("method manual"));
        for c in out.commands {
            console::send(&mut commands, c).await.unwrap();
        }
        commands
    });
    let mut blind = Vec::new();
    headless::run_with_screens(
        &mut s.engine,
        &mut s.answers,
        &mut screens,
        vec![],
        ms(800),
        RATE,
        |_, _, s| blind.push(s.participant.blind()),
    )
    .await;
    let _commands = toggle.await.unwrap();
    assert_eq!(blind.first(), Some(&true));
    assert_eq!(blind.last(), Some(&false));
    until(&heard, |h| {
        h.trials().last().is_some_and(|t| !t.participant_blind)
    })
    .await;
    let h = heard.lock().unwrap();
    let last = *h.trials().last().unwrap();
    assert_eq!(
        last.view.message.as_ref().unwrap().text,
        "The participant's screen shows the method"
    );
}

#[test]
fn a_second_session_on_a_socket_is_refused_and_a_stale_socket_replaced() {
    let (_dir, place) = place();
    let first = Server::start(place.clone()).unwrap();
    let e = Server::start(place.clone()).err().expect("refused");
    assert!(matches!(e, PlaceError::AlreadyRunning { .. }), "{e}");
    assert!(e.to_string().contains("lams attach"), "{e}");
    drop(first);
    assert!(!place.socket().exists(), "the socket goes with its session");
    // A socket left by a session that is gone (killed: nobody holds the lock).
    drop(std::os::unix::net::UnixListener::bind(place.socket()).unwrap());
    std::fs::set_permissions(place.socket(), std::fs::Permissions::from_mode(0o600)).unwrap();
    assert!(place.socket().exists());
    let again = Server::start(place.clone()).expect("the stale socket is replaced");
    drop(again);
}

#[test]
fn a_socket_or_its_dir_open_to_others_or_not_ours_is_refused() {
    let (dir, place) = place();
    let me = current_user().unwrap();
    // The directory open to others.
    std::fs::create_dir(&place.dir).unwrap();
    std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let e = Server::start(place.clone()).err().expect("refused");
    assert!(matches!(e, PlaceError::TooOpen { mode: 0o755, .. }), "{e}");
    std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    // A stale socket open to others.
    drop(std::os::unix::net::UnixListener::bind(place.socket()).unwrap());
    std::fs::set_permissions(place.socket(), std::fs::Permissions::from_mode(0o666)).unwrap();
    let e = Server::start(place.clone()).err().expect("refused");
    assert!(matches!(e, PlaceError::TooOpen { mode: 0o666, .. }), "{e}");
    // Something else where the socket goes.
    std::fs::remove_file(place.socket()).unwrap();
    std::fs::write(place.socket(), "not a socket").unwrap();
    let e = Server::start(place.clone()).err().expect("refused");
    assert!(matches!(e, PlaceError::WrongKind { .. }), "{e}");
    // A directory that belongs to someone else: made so as root, else one of root's.
    let theirs = if me == 0 {
        let d = dir.path().join("theirs");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&d, Some(65534), Some(65534)).unwrap();
        d
    } else {
        Path::new("/").to_path_buf()
    };
    let e = Server::start(Place::in_dir(&theirs, "test").unwrap())
        .err()
        .expect("refused");
    assert!(matches!(e, PlaceError::NotOwned { .. }), "{e}");
    // The check itself, with a user who is not the owner.
    let e = check(
        &theirs,
        Access {
            owner: me,
            mode: 0o700,
        },
        me + 1,
        0o700,
    )
    .unwrap_err();
    assert!(e.to_string().contains("not to you"), "{e}");
}

#[tokio::test]
async fn a_console_refuses_a_place_that_is_not_private() {
    let (_dir, place) = place();
    let server = Server::start(place.clone()).unwrap();
    std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o711)).unwrap();
    let e = console::connect(&place).await.err().expect("refused");
    assert!(e.to_string().contains("open to other users"), "{e}");
    std::fs::set_permissions(&place.dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    drop(server);
    let e = console::connect(&place).await.err().expect("no session");
    assert!(e.to_string().contains("no session runs"), "{e}");
}

/// The water-pouring trial under LAMS with the fixture's rules, after a few events: the
/// session both screens draw.
fn lams_session() -> (Engine, Answers) {
    let dir = tempfile::tempdir().unwrap();
    let path = learning::path(dir.path(), "P01", "water-pouring");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rules/water-pouring.json"),
        &path,
    )
    .unwrap();
    let learning: Learning = learning::load(&path, "water-pouring").unwrap();
    let mut options =
        support::engine::options(Method::Lams, Err(NoLlm::settings("no LLM in this test")));
    options.trial.method_setup = MethodSetup {
        learning,
        ..MethodSetup::default()
    };
    let (mut engine, answers) = Engine::new(options).unwrap();
    engine.feed(Event::Start);
    engine.feed(Event::DPad(Direction::Up));
    (engine, answers)
}

#[tokio::test]
async fn both_screens_draw_the_same_session_from_the_same_app() {
    let (rig, _answers) = lams_session();
    let screens = screens(None);
    let theme = Theme::default();
    // What the console receives is what was sent, through the wire.
    let snapshot = Snapshot::of(&screens.facts(&rig.session), true);
    let framed = wire::encode(
        &ToConsole::Screen(Screen::Trial(Box::new(snapshot.clone()))),
        wire::MAX_TO_CONSOLE,
    )
    .unwrap();
    let back: ToConsole = wire::read(&mut &framed[..], wire::MAX_TO_CONSOLE)
        .await
        .unwrap()
        .unwrap();
    let ToConsole::Screen(received) = back else {
        panic!("{back:?}")
    };
    let mut console = Console::new(&Keyboard::default());
    console.show(received);
    let experimenter = console_text(&mut console, &theme);
    let participant = participant_text(&screens, &rig, &theme);
    insta::assert_snapshot!("console_trial", experimenter);
    insta::assert_snapshot!("participant_trial", participant);
    // The console's rule editor opens on the console alone.
    console.key(ch('r'), Duration::ZERO);
    assert!(console.app().editor().is_some());
    insta::assert_snapshot!("console_editor", console_text(&mut console, &theme));
    assert_eq!(participant_text(&screens, &rig, &theme), participant);
}

/// P01's water pouring in two trials, LAMS done and `second` next: the study screen's schedule
/// and status.
fn two_trials(
    second: Method,
) -> (
    Vec<lams::study::schedule::ScheduledTrial>,
    Vec<lams::study::schedule::TrialStatus>,
) {
    use lams::study::schedule::{ScheduledTrial, TrialStatus};
    let trial = |number, method| ScheduledTrial {
        number,
        participant: "P01".into(),
        task: "water-pouring".into(),
        layout: 0,
        trial: 1,
        position: number,
        method,
    };
    let schedule = vec![trial(1, Method::Lams), trial(2, second)];
    let status = vec![
        TrialStatus::Done {
            file: "lams-trial1.jsonl".into(),
        },
        TrialStatus::Pending,
    ];
    (schedule, status)
}

#[test]
fn the_study_screen_on_a_console_sends_its_choices_and_q_closes_the_console() {
    use lams::tui::study_screen::StudyScreen;
    let (schedule, status) = two_trials(Method::Grouped);
    let mut console = Console::new(&Keyboard::default());
    console.show(Screen::Study(Box::new(StudyScreen::new(
        schedule.clone(),
        status.clone(),
        true,
    ))));
    let sent = |console: &mut Console, keys: &[KeyEvent]| -> Vec<ConsoleCommand> {
        keys.iter()
            .flat_map(|k| console.key(*k, Duration::ZERO).commands)
            .collect()
    };
    assert_eq!(
        sent(&mut console, &[press(KeyCode::Enter)]),
        vec![ConsoleCommand::Study(StudyStep::Start)]
    );
    // Repeat asks first, on the console too; only y sends it.
    assert_eq!(sent(&mut console, &[ch('r')]), vec![]);
    assert!(
        console_text(&mut console, &Theme::default())
            .contains("Repeat trial 1, water-pouring, layout 0? y/n")
    );
    assert_eq!(
        sent(&mut console, &[ch('y')]),
        vec![ConsoleCommand::Study(StudyStep::RepeatLast)]
    );
    // The e-stop works while a question is asked.
    assert_eq!(
        sent(&mut console, &[ch('r'), ch(' ')]),
        vec![ConsoleCommand::EStop]
    );
    assert_eq!(sent(&mut console, &[ch('n')]), vec![]);
    assert_eq!(sent(&mut console, &[ch(' ')]), vec![ConsoleCommand::EStop]);
    assert_eq!(
        sent(&mut console, &[ch('b')]),
        vec![ConsoleCommand::ToggleBlind]
    );
    // A skip reason is typed here, Space and q included, and sent whole.
    let mut keys = vec![ch('s')];
    keys.extend("no cap, q".chars().map(ch));
    keys.push(press(KeyCode::Enter));
    keys.push(ch('y'));
    assert_eq!(
        sent(&mut console, &keys),
        vec![ConsoleCommand::Study(StudyStep::Skip("no cap, q".into()))]
    );
    // u undoes the last repeat or skip when the session offers it.
    assert_eq!(sent(&mut console, &[ch('u')]), vec![]);
    let mut offered = StudyScreen::new(schedule.clone(), status.clone(), true);
    offered.undo = Some(lams::study::workflow::Undo::Skip {
        trial: schedule[1].clone(),
    });
    console.show(Screen::Study(Box::new(offered)));
    assert_eq!(
        sent(&mut console, &[ch('u')]),
        vec![ConsoleCommand::Study(StudyStep::Undo)]
    );
    // h (homing) is for the terminal at the arm; q closes the console, not the study.
    assert_eq!(sent(&mut console, &[ch('h')]), vec![]);
    let out = console.key(ch('q'), Duration::ZERO);
    assert!(out.detach && out.commands.is_empty());
    // While the participant answers the questionnaire, the console says so; q still closes it.
    console.show(Screen::Waiting("The participant is answering".into()));
    assert!(console_text(&mut console, &Theme::default()).contains("The participant is answering"));
    assert!(console.key(ch('q'), Duration::ZERO).detach);
}

/// The experimenter's console shows the method between trials, next and before, though the
/// participant's screen is blind; the terminal at the robot PC hides it.
#[test]
fn the_study_screen_on_a_console_shows_the_method_while_the_participant_is_blind() {
    use lams::tui::study_screen::StudyScreen;
    let (schedule, status) = two_trials(Method::StaticLlm);
    let shown = StudyScreen::new(schedule, status, true);
    let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
    terminal
        .draw(|f| shown.render(&Theme::default(), f))
        .unwrap();
    let at_the_arm = support::screen_text(terminal.backend().buffer());
    assert!(at_the_arm.contains("(hidden)"), "{at_the_arm}");
    assert!(
        !at_the_arm.contains("lams") && !at_the_arm.contains("static"),
        "{at_the_arm}"
    );
    let mut console = Console::new(&Keyboard::default());
    console.show(Screen::Study(Box::new(shown.clone())));
    // And so it stays as the screen follows the session's.
    console.show(Screen::Study(Box::new(shown)));
    let text = console_text(&mut console, &Theme::default());
    assert!(!text.contains("hidden"), "{text}");
    assert!(
        text.contains(&Method::StaticLlm.to_string()),
        "the next trial's: {text}"
    );
    assert!(
        text.contains(&format!("1. water-pouring trial 1 {}", Method::Lams)),
        "{text}"
    );
    assert!(text.contains("The participant's screen is blind"), "{text}");
    // Each screen lists its own keys: the console has no homing and no pause (q closes it).
    // (The hint may wrap in a narrow box.)
    assert!(
        text.contains("Enter start · r repeat last · s skip · b participant blind")
            && text.contains("q close console"),
        "{text}"
    );
    assert!(
        !text.contains("arm home") && !text.contains("pause"),
        "{text}"
    );
    assert!(
        at_the_arm.contains("Enter start · r repeat last · s skip · h arm home (hold) · b blind"),
        "{at_the_arm}"
    );
    assert!(
        at_the_arm.contains("pause") && !at_the_arm.contains("close"),
        "{at_the_arm}"
    );
}

/// `lams` for the headless tests: a private home and runtime dir.
fn lams_in(home: &Path) -> std::process::Command {
    let mut c = support::lams(home);
    c.env("XDG_RUNTIME_DIR", home.join("run"));
    c
}

#[tokio::test]
async fn lams_run_headless_serves_consoles_and_refuses_a_second_session() {
    let home = tempfile::tempdir().unwrap();
    std::fs::create_dir(home.path().join("run")).unwrap();
    std::fs::set_permissions(
        home.path().join("run"),
        std::fs::Permissions::from_mode(0o700),
    )
    .unwrap();
    let args = ["run", "--headless", "--method", "manual", "--socket", "lab"];
    let mut first = lams_in(home.path())
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let place = Place::in_dir(home.path().join("run/lams"), "lab").unwrap();
    let t0 = Instant::now();
    while !place.socket().exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "no socket");
        tokio::time::sleep(ms(20)).await;
    }
    let (mut commands, heard) = attach(&place).await;
    until(&heard, |h| !h.trials().is_empty()).await;
    console::send(&mut commands, ConsoleCommand::EStop)
        .await
        .unwrap();
    until(&heard, |h| {
        h.trials()
            .last()
            .is_some_and(|t| t.view.motion == MotionState::EStop)
    })
    .await;
    {
        let h = heard.lock().unwrap();
        let last = *h.trials().last().unwrap();
        assert_eq!(last.view.method, "manual");
        assert!(
            last.view.inputs.iter().all(|i| i != "keyboard"),
            "headless: no keyboard"
        );
    }
    // A second session on the same name is refused, and says so.
    let second = lams_in(home.path()).args(args).output().unwrap();
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("a session already runs"), "{err}");
    // SIGTERM ends the first; the console hears the session end.
    let pid = first.id().to_string();
    std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    let status = first.wait().unwrap();
    assert!(status.success(), "{status:?}");
    until(&heard, |h| h.closed).await;
    assert_eq!(
        heard.lock().unwrap().bye.as_deref(),
        Some("the session ended")
    );
    assert!(!place.socket().exists());
}

#[tokio::test]
async fn a_consoles_edit_stays_in_its_editor_until_the_session_sends_it_back() {
    let (rig, _answers) = lams_session();
    let snapshot = Snapshot::of(&screens(None).facts(&rig.session), true);
    let rules = snapshot.editable_rules.clone().unwrap();
    let with_rules = |rules: Vec<String>| {
        let mut s = snapshot.clone();
        s.editable_rules = Some(rules.clone());
        s.view.rules = rules;
        Screen::Trial(Box::new(s))
    };
    let theme = Theme::default();
    let mut console = Console::new(&Keyboard::default());
    console.show(with_rules(rules.clone()));
    console.key(ch('r'), Duration::ZERO);
    let out = console.key(ch('d'), Duration::ZERO);
    let edited = rules[1..].to_vec();
    assert_eq!(out.commands, vec![ConsoleCommand::SetRules(edited.clone())]);
    // The screens before the session took the edit in still have the old rules: the editor
    // keeps the edit, and does not take them for a revision by the rule writer.
    console.show(with_rules(rules.clone()));
    let text = console_text(&mut console, &theme);
    assert!(!text.contains("revised"), "{text}");
    assert_eq!(console.app().editor().unwrap().rules(), &edited[..]);
    console.show(with_rules(edited.clone()));
    assert!(!console_text(&mut console, &theme).contains("revised"));
    // A revision by the rule writer is taken in, and said.
    let revised = vec!["Pitch up before grasping the bottle.".to_string()];
    console.show(with_rules(revised.clone()));
    let text = console_text(&mut console, &theme);
    assert!(text.contains("revised"), "{text}");
    assert_eq!(console.app().editor().unwrap().rules(), &revised[..]);
}
