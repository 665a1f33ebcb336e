//! A stand-in LLM server on loopback that misbehaves on a schedule, for soaking `lams study
//! run` (scripts/soak.sh, docs/soak.md): it speaks OpenAI's chat-completions protocol as lams
//! uses it — a mode request (`logprobs: true`) is answered with one letter per group and its
//! token log-probabilities, drawn from a seed so the modes vary plausibly; a rule-writing or
//! cache-warming request with plain text — and, among those answers, fails the way real
//! servers fail:
//!
//! - **slow**: the answer comes after `--slow-ms` (a loaded llama.cpp server, whose request
//!   waits for a free slot; OpenAI under load).
//! - **500**: `{"error":{"message":…,"type":"server_error"}}`, as OpenAI's `server_error`.
//! - **429**: OpenAI's rate limit, `{"error":{…,"type":"requests","code":"rate_limit_exceeded"}}`
//!   with `Retry-After: 1` (not `insufficient_quota`, which waiting does not cure and lams does
//!   not retry).
//! - **503**: llama.cpp's server while it loads its model,
//!   `{"error":{"code":503,"message":"Loading model","type":"unavailable_error"}}`.
//! - **reset**: the request is read and the connection reset (RST, no answer), as a server
//!   killed or restarted mid-request, or a proxy dropping it.
//! - **garbage**: a 200 whose body is not a completion (an HTML error page from a proxy).
//! - **down**: from `--down-at` seconds for `--down-for` seconds nobody listens on the port
//!   (connections are refused), as while the server restarts.
//!
//! ```sh
//! cargo run --example mock_llm -- --port 8088 --seed 7 --fault-rate 0.3 --down-at 120 \
//!     --record faults.jsonl
//! lams run --llm-url http://127.0.0.1:8088/v1 --model mock …   # in another terminal
//! ```
//!
//! Every request is written to `--record` (one JSON line: the request's number, its kind, the
//! fault or `ok`, seconds since the start), and the down time's start and end, so a soak can
//! count what it injected. SIGTERM or Ctrl-C end it.

#[path = "../tests/support/mock_llm.rs"]
mod mock_llm;

use mock_llm::{Reply, Seen, answer, mode_answer, read_request, status, text_answer};
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;

/// The faults, in the order the schedule takes them round.
const FAULTS: [&str; 6] = ["slow", "500", "429", "503", "reset", "garbage"];

struct Options {
    port: u16,
    seed: u64,
    /// The share of requests that get a fault (0 to 1).
    fault_rate: f64,
    slow: Duration,
    down_at: Option<Duration>,
    down_for: Duration,
    record: Option<std::path::PathBuf>,
}

fn usage() -> ! {
    eprintln!(
        "usage: mock_llm [--port N] [--seed N] [--fault-rate P] [--slow-ms MS] \
         [--down-at SECS] [--down-for SECS] [--record FILE]"
    );
    std::process::exit(2)
}

fn options() -> Options {
    let mut o = Options {
        port: 8088,
        seed: 1,
        fault_rate: 0.25,
        slow: Duration::from_millis(2500),
        down_at: None,
        down_for: Duration::from_secs(60),
        record: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let Some(value) = args.next() else { usage() };
        let number = |v: &str| -> f64 {
            v.parse().unwrap_or_else(|_| {
                eprintln!("mock_llm: {flag} {v}: not a number");
                std::process::exit(2)
            })
        };
        match flag.as_str() {
            "--port" => o.port = number(&value) as u16,
            "--seed" => o.seed = number(&value) as u64,
            "--fault-rate" => o.fault_rate = number(&value).clamp(0.0, 1.0),
            "--slow-ms" => o.slow = Duration::from_millis(number(&value) as u64),
            "--down-at" => o.down_at = Some(Duration::from_secs_f64(number(&value).max(0.0))),
            "--down-for" => o.down_for = Duration::from_secs_f64(number(&value).max(0.0)),
            "--record" => o.record = Some(value.into()),
            _ => usage(),
        }
    }
    o
}

/// The schedule's state: the generator, the requests seen, the next fault in the round.
struct Schedule {
    rng: u64,
    requests: u64,
    next_fault: usize,
    fault_rate: f64,
    t0: Instant,
    record: Option<std::fs::File>,
}

impl Schedule {
    fn draw(&mut self) -> f64 {
        (lams::core::splitmix64(&mut self.rng) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The fault for the next request, or `None` to answer it well.
    fn fault(&mut self) -> Option<&'static str> {
        self.requests += 1;
        (self.draw() < self.fault_rate).then(|| {
            let f = FAULTS[self.next_fault % FAULTS.len()];
            self.next_fault += 1;
            f
        })
    }

    fn note(&mut self, kind: &str, what: &str) {
        let line = serde_json::json!({
            "request": self.requests,
            "kind": kind,
            "fault": what,
            "at_s": (self.t0.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        });
        if let Some(f) = self.record.as_mut() {
            let _ = writeln!(f, "{line}");
        }
    }
}

/// A mode answer for every group: a letter of the group drawn, with its probability between
/// 0.5 and 0.95 and the rest shared by the group's other letters.
fn plausible_mode(s: &mut Schedule) -> Vec<u8> {
    use lams::core::Direction;
    let mut alternatives: Vec<Vec<(char, f64)>> = Vec::new();
    let mut letters = Vec::new();
    for d in Direction::ALL {
        let n = d.group().len().max(1);
        let top = ((s.draw() * n as f64) as usize).min(n - 1);
        let p = 0.5 + 0.45 * s.draw();
        let rest = if n > 1 {
            (1.0 - p) / (n - 1) as f64
        } else {
            0.0
        };
        let letter = (b'A' + top as u8) as char;
        letters.push(letter);
        alternatives.push(
            (0..n)
                .map(|i| {
                    let c = (b'A' + i as u8) as char;
                    (c, if i == top { p } else { rest })
                })
                .filter(|(_, q)| *q > 0.0)
                .collect(),
        );
    }
    let groups: [(char, &[(char, f64)]); 4] =
        std::array::from_fn(|i| (letters[i], alternatives[i].as_slice()));
    mode_answer(groups)
}

const RULES: &str = "- Before a grasp, use the translations that close the distance to the object.\n\
                     - While an object is held, move up before moving sideways.";

/// The reply to `seen` under the schedule, and what it was (for the record).
fn reply(s: &mut Schedule, seen: &Seen, slow: Duration) -> (Reply, &'static str, &'static str) {
    let body: Option<serde_json::Value> = serde_json::from_slice(&seen.body).ok();
    let mode = body
        .as_ref()
        .and_then(|b| b.get("logprobs"))
        .and_then(serde_json::Value::as_bool)
        == Some(true);
    let kind = if mode { "mode" } else { "text" };
    let good = || {
        if mode { None } else { Some(text_answer(RULES)) }
    };
    if body.is_none() {
        return (
            status(
                400,
                r#"{"error":{"message":"the body is not JSON","type":"invalid_request_error"}}"#,
            ),
            kind,
            "bad-request",
        );
    }
    let fault = s.fault();
    let answer_well = |s: &mut Schedule| mock_llm::ok(good().unwrap_or_else(|| plausible_mode(s)));
    let r = match fault {
        None => answer_well(s),
        Some("slow") => Reply::Delay(slow, Box::new(answer_well(s))),
        Some("500") => status(
            500,
            r#"{"error":{"message":"The server had an error while processing your request.","type":"server_error","param":null,"code":null}}"#,
        ),
        Some("429") => Reply::Http {
            status: 429,
            headers: vec![("Retry-After", "1".to_string())],
            body: br#"{"error":{"message":"Rate limit reached for requests","type":"requests","param":null,"code":"rate_limit_exceeded"}}"#.to_vec(),
        },
        Some("503") => status(
            503,
            r#"{"error":{"code":503,"message":"Loading model","type":"unavailable_error"}}"#,
        ),
        Some("reset") => Reply::HangUp,
        Some(_) => mock_llm::ok("<html><body><h1>502 Bad Gateway</h1></body></html>"),
    };
    (r, kind, fault.unwrap_or("ok"))
}

async fn serve(o: Options) -> std::io::Result<()> {
    let record = match &o.record {
        Some(p) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)?,
        ),
        None => None,
    };
    let schedule = Arc::new(Mutex::new(Schedule {
        rng: o.seed.max(1),
        requests: 0,
        next_fault: 0,
        fault_rate: o.fault_rate,
        t0: Instant::now(),
        record,
    }));
    let t0 = Instant::now();
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], o.port));
    let mut down_done = o.down_at.is_none();
    loop {
        let listener = TcpListener::bind(addr).await?;
        eprintln!("mock_llm: listening on http://{addr}/v1");
        let down_at = o.down_at.filter(|_| !down_done);
        let until_down = async move {
            match down_at {
                Some(at) => tokio::time::sleep(at.saturating_sub(t0.elapsed())).await,
                None => std::future::pending().await,
            }
        };
        tokio::pin!(until_down);
        loop {
            tokio::select! {
                accepted = listener.accept() => {
                    let Ok((mut stream, _)) = accepted else { continue };
                    let schedule = schedule.clone();
                    let slow = o.slow;
                    tokio::spawn(async move {
                        let Ok(Some(seen)) = read_request(&mut stream).await else { return };
                        let r = {
                            let mut s = schedule.lock().unwrap_or_else(|e| e.into_inner());
                            let (r, kind, what) = reply(&mut s, &seen, slow);
                            s.note(kind, what);
                            r
                        };
                        if matches!(r, Reply::HangUp) {
                            // A reset, not a polite close: the peer sees ECONNRESET.
                            let _ = stream.set_zero_linger();
                            drop(stream);
                            return;
                        }
                        let _ = answer(&mut stream, r).await;
                    });
                }
                _ = &mut until_down => break,
            }
        }
        // Down: nobody listens on the port for a while.
        drop(listener);
        down_done = true;
        eprintln!("mock_llm: down for {:?}", o.down_for);
        schedule
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .note("server", "down");
        tokio::time::sleep(o.down_for).await;
        schedule
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .note("server", "up");
    }
}

fn main() {
    let o = options();
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("mock_llm: {e}");
            std::process::exit(1)
        }
    };
    let outcome = rt.block_on(async {
        tokio::select! {
            r = serve(o) => r,
            _ = tokio::signal::ctrl_c() => Ok(()),
        }
    });
    if let Err(e) = outcome {
        eprintln!("mock_llm: {e}");
        std::process::exit(1);
    }
}
