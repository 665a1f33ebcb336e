//! A scripted OpenAI-compatible server on loopback, shared by the test files that need an
//! LLM. It is a few dozen lines of tokio because it has to misbehave at the byte level (stall,
//! hang up, lie about its length, stream without end), which a mocking framework makes harder.

#![allow(dead_code)]

use serde_json::Value;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// One scripted answer, used for one request.
#[derive(Clone)]
pub enum Reply {
    Http {
        status: u16,
        headers: Vec<(&'static str, String)>,
        body: Vec<u8>,
    },
    /// Wait, then answer.
    Delay(Duration, Box<Reply>),
    /// A 200 whose body is `len` bytes of spaces, announced by Content-Length or chunked.
    Flood { len: usize, chunked: bool },
    /// Read the request, then close the connection without a word.
    HangUp,
}

pub fn ok(body: impl Into<Vec<u8>>) -> Reply {
    status(200, body)
}

pub fn status(code: u16, body: impl Into<Vec<u8>>) -> Reply {
    Reply::Http {
        status: code,
        headers: vec![],
        body: body.into(),
    }
}

pub fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/llm/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// What the server saw of one request.
#[derive(Debug, Clone)]
pub struct Seen {
    pub at: Instant,
    pub request_line: String,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Seen {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap()
    }
}

pub struct MockServer {
    pub addr: SocketAddr,
    seen: Arc<Mutex<Vec<Seen>>>,
    task: tokio::task::JoinHandle<()>,
}

/// Chooses the reply to a request from what it says.
pub type Handler = Arc<dyn Fn(&Seen) -> Reply + Send + Sync>;

enum Script {
    Queue(VecDeque<Reply>),
    Handler(Handler),
}

impl MockServer {
    /// A server that answers requests with `script`, in order.
    pub async fn start(script: Vec<Reply>) -> MockServer {
        MockServer::with_script(Script::Queue(VecDeque::from(script))).await
    }

    /// A server that answers each request with what `handler` makes of it.
    pub async fn answering(handler: impl Fn(&Seen) -> Reply + Send + Sync + 'static) -> MockServer {
        MockServer::with_script(Script::Handler(Arc::new(handler))).await
    }

    async fn with_script(script: Script) -> MockServer {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let script = Arc::new(Mutex::new(script));
        let seen2 = seen.clone();
        let task = tokio::spawn(async move {
            while let Ok((stream, _)) = listener.accept().await {
                let (seen, script) = (seen2.clone(), script.clone());
                tokio::spawn(async move {
                    let _ = serve(stream, seen, script).await;
                });
            }
        });
        MockServer { addr, seen, task }
    }

    pub fn base_url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

impl Drop for MockServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn serve(
    mut stream: TcpStream,
    seen: Arc<Mutex<Vec<Seen>>>,
    script: Arc<Mutex<Script>>,
) -> std::io::Result<()> {
    let Some(request) = read_request(&mut stream).await? else {
        return Ok(());
    };
    seen.lock().unwrap().push(request.clone());
    let reply = match &mut *script.lock().unwrap() {
        Script::Queue(q) => q
            .pop_front()
            .unwrap_or_else(|| status(599, "the test script has no more replies")),
        Script::Handler(h) => h(&request),
    };
    answer(&mut stream, reply).await
}

/// Reads one request (its head, and its body by Content-Length); `None` when the client closed
/// before a whole head came.
pub async fn read_request(stream: &mut TcpStream) -> std::io::Result<Option<Seen>> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 8192];
    let head_end = loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(None);
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).into_owned();
    let mut lines = head.split("\r\n");
    let request_line = lines.next().unwrap_or_default().to_owned();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(n, v)| (n.trim().to_owned(), v.trim().to_owned()))
        .collect();
    let len: usize = headers
        .iter()
        .find(|(n, _)| n.eq_ignore_ascii_case("content-length"))
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or(0);
    while buf.len() < head_end + len {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    Ok(Some(Seen {
        at: Instant::now(),
        request_line,
        headers,
        body: buf[head_end..].to_vec(),
    }))
}

/// Sends `reply` on `stream`, then closes it.
pub async fn answer(stream: &mut TcpStream, mut reply: Reply) -> std::io::Result<()> {
    while let Reply::Delay(d, next) = reply {
        tokio::time::sleep(d).await;
        reply = *next;
    }
    match reply {
        Reply::Http {
            status,
            headers,
            body,
        } => {
            let mut head = format!(
                "HTTP/1.1 {status} Scripted\r\nContent-Type: application/json\r\n\
                 Content-Length: {}\r\nConnection: close\r\n",
                body.len()
            );
            for (n, v) in headers {
                head.push_str(&format!("{n}: {v}\r\n"));
            }
            head.push_str("\r\n");
            stream.write_all(head.as_bytes()).await?;
            stream.write_all(&body).await?;
        }
        Reply::Flood { len, chunked } => {
            let framing = if chunked {
                "Transfer-Encoding: chunked".to_owned()
            } else {
                format!("Content-Length: {len}")
            };
            stream
                .write_all(
                    format!(
                        "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n{framing}\r\n\r\n"
                    )
                    .as_bytes(),
                )
                .await?;
            let block = vec![b' '; 64 * 1024];
            let mut sent = 0;
            while sent < len {
                let n = block.len().min(len - sent);
                if chunked {
                    stream.write_all(format!("{n:x}\r\n").as_bytes()).await?;
                }
                stream.write_all(&block[..n]).await?;
                if chunked {
                    stream.write_all(b"\r\n").await?;
                }
                sent += n;
            }
            if chunked {
                stream.write_all(b"0\r\n\r\n").await?;
            }
        }
        Reply::HangUp | Reply::Delay(..) => {}
    }
    stream.shutdown().await
}

/// The letters of the start mapping (A in every group), each certain: for [`mode_answer`].
pub const TRANSLATE_ANSWER: [(char, &[(char, f64)]); 4] = [
    ('A', &[('A', 1.0)]),
    ('A', &[('A', 1.0)]),
    ('A', &[('A', 1.0)]),
    ('A', &[('A', 1.0)]),
];

/// An OpenAI-shaped chat completion answering with `letters` (one per group, in
/// `Direction::ALL` order), where each group's letter token carries `alternatives` as its
/// top log-probabilities (letter, probability). Token boundaries fall as real tokenizers put
/// them: the letter is its own token.
pub fn mode_answer(letters: [(char, &[(char, f64)]); 4]) -> Vec<u8> {
    use lams::core::Direction;
    let mut tokens: Vec<Value> = Vec::new();
    let mut text = String::new();
    let mut push = |t: &str, top: Vec<(String, f64)>, text: &mut String| {
        text.push_str(t);
        let lp = top.first().map_or(0.0, |(_, p)| p.ln());
        tokens.push(serde_json::json!({
            "token": t,
            "logprob": lp,
            "bytes": t.as_bytes(),
            "top_logprobs": top.iter().map(|(tok, p)| serde_json::json!({
                "token": tok, "logprob": p.ln(), "bytes": tok.as_bytes()
            })).collect::<Vec<_>>(),
        }));
    };
    for (i, (d, (letter, alts))) in Direction::ALL.iter().zip(letters).enumerate() {
        let lead = if i == 0 {
            "{\"".to_string()
        } else {
            "\", \"".to_string()
        };
        push(
            &format!("{lead}Group {}\": \"", d.group_number()),
            vec![(format!("{lead}Group {}\": \"", d.group_number()), 1.0)],
            &mut text,
        );
        let mut top: Vec<(String, f64)> = alts.iter().map(|(c, p)| (c.to_string(), *p)).collect();
        // The chosen token comes first, as servers list it.
        top.sort_by_key(|(tok, _)| *tok != letter.to_string());
        push(&letter.to_string(), top, &mut text);
        let idx = (letter as u8 - b'A') as usize;
        let label = d.group().get(idx).map_or("?", |a| a.label());
        push(
            &format!(": {label}"),
            vec![(format!(": {label}"), 1.0)],
            &mut text,
        );
    }
    push("\"}", vec![("\"}".to_string(), 1.0)], &mut text);
    serde_json::to_vec(&serde_json::json!({
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "model": "test-model",
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": text},
            "logprobs": {"content": tokens},
            "finish_reason": "stop"
        }],
        "usage": {"prompt_tokens": 900, "completion_tokens": 40, "total_tokens": 940}
    }))
    .unwrap()
}

/// An OpenAI-shaped plain completion whose text is `text` (the rule writer's answer).
pub fn text_answer(text: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "model": "test-model",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 500, "completion_tokens": 30, "total_tokens": 530}
    }))
    .unwrap()
}

/// Whether a request asks for a mode (token probabilities) rather than rules.
pub fn is_mode_request(seen: &Seen) -> bool {
    seen.json().get("logprobs").and_then(Value::as_bool) == Some(true)
}

/// The system and user messages of a request.
pub fn messages(seen: &Seen) -> (String, String) {
    let v = seen.json();
    let get = |i: usize| {
        v["messages"][i]["content"]
            .as_str()
            .unwrap_or_default()
            .to_string()
    };
    (get(0), get(1))
}
