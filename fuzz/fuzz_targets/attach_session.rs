//! What the session reads from a console, as the console server reads it: length-prefixed
//! `ToSession` messages in pieces of any size (`server::read_commands`, at most 256 KiB a
//! message, a longer claim refused before anything is read), each command then checked
//! against the session as a trial's screens check it (`attach::accept`) and the events it makes
//! fed to a session. A console that sends anything at all must end in a reason, never a
//! panic, a hang or a buffer of the size it claims.
#![no_main]
lams_fuzz::capped!();

use lams::core::task::Task;
use lams::runtime::attach::server::read_commands;
use lams::runtime::attach::{Arrival, accept};
use lams::session::methods::{Method, MethodSetup, method};
use lams::session::{Session, Setup};
use lams::store::config::Config;
use std::sync::OnceLock;

fn task() -> &'static Task {
    static TASK: OnceLock<Task> = OnceLock::new();
    TASK.get_or_init(|| Task::load("water-pouring", None).expect("the bundled task loads"))
}

fuzz_target!(|data: &[u8]| {
    let mut stream = lams_fuzz::Pieces::from_input(data);
    // Room for every message the input can hold (each is at least its 4-byte length), so the
    // reader never waits for the session to take one.
    let (tx, mut rx) = tokio::sync::mpsc::channel(data.len() / 4 + 1);
    let reason = lams_fuzz::now(read_commands(1, &mut stream, &tx));
    assert!(!reason.is_empty(), "a console's end has a reason");
    let lams = method(Method::Lams, &MethodSetup::default()).expect("LAMS builds");
    let mut session =
        Session::new(Setup::new(task().clone(), 0, &Config::default()), lams).expect("a session");
    while let Ok(message) = rx.try_recv() {
        if let Arrival::Command(command) = message.arrival {
            match accept(command, &session, message.console) {
                Ok(events) => {
                    for event in events {
                        let _ = session.handle(event);
                    }
                }
                Err(why) => assert!(!why.is_empty()),
            }
        }
    }
});
