//! The chat client against a scripted OpenAI-compatible server on loopback: the request it
//! sends (key, logprobs, schema), and the faults a real server produces — slow answers, no
//! server, 5xx and 429 with `Retry-After`, broken JSON, a hang-up, a flood — each ending in a
//! clear error or a retried success, never a panic.
//!
//! The mock server is a few dozen lines of tokio: it has to misbehave at the byte level
//! (stall, hang up, lie about its length, stream without end), which a mocking framework
//! makes harder, and it adds no dependency.

mod support;

use lams::llm::{ApiKey, LlmClient, LlmConfig, LlmError, Message, answer_schema, read_letters};
use std::time::{Duration, Instant};
use support::mock_llm::{MockServer, Reply, fixture, ok, status};

const KEY: &str = "sk-test-0123456789abcdef";

/// A config for tests: short timeouts and backoffs, the test key.
fn config(base_url: String) -> LlmConfig {
    LlmConfig {
        base_url,
        model: "test-model".into(),
        api_key: Some(ApiKey::new(KEY).unwrap()),
        connect_timeout: Duration::from_millis(500),
        request_timeout: Duration::from_millis(800),
        max_retries: 2,
        backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(40),
        max_retry_after: Duration::from_secs(2),
        ..LlmConfig::default()
    }
}

fn prompt() -> Vec<Message> {
    vec![
        Message::system("You choose robot modes."),
        Message::user("The gripper is open."),
    ]
}

#[track_caller]
fn assert_no_key(e: &LlmError) {
    let shown = format!("{e} | {e:?}");
    assert!(!shown.contains(KEY), "key leaked: {shown}");
    assert!(!shown.contains("0123456789abcdef"), "key leaked: {shown}");
}

#[tokio::test]
async fn sends_the_key_and_logprobs_and_reads_letters_end_to_end() {
    let server = MockServer::start(vec![ok(fixture("openai.json"))]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    assert!(!format!("{client:?}").contains(KEY));
    let c = client.complete(&prompt()).await.unwrap();
    assert_eq!(c.attempts, 1);
    assert!(c.latency > Duration::ZERO);
    let r = read_letters(&c);
    let up = r[0].as_ref().unwrap();
    assert!((up.covered_mass - 0.98).abs() < 1e-6);
    assert!((up.probability(lams::core::Action::PitchUp) - 0.6 / 0.98).abs() < 1e-6);

    let seen = server.seen();
    assert_eq!(seen.len(), 1);
    assert_eq!(seen[0].request_line, "POST /v1/chat/completions HTTP/1.1");
    assert_eq!(
        seen[0].header("authorization"),
        Some(format!("Bearer {KEY}").as_str())
    );
    assert_eq!(seen[0].header("content-type"), Some("application/json"));
    let body = seen[0].json();
    assert_eq!(body["model"], "test-model");
    assert_eq!(body["logprobs"], true);
    assert_eq!(body["top_logprobs"], 20);
    assert_eq!(body["temperature"], 0.0);
    assert_eq!(body["max_tokens"], 120);
    assert_eq!(body["messages"][0]["role"], "system");
    assert_eq!(body["messages"][1]["content"], "The gripper is open.");
    assert!(body.get("response_format").is_none());
}

#[tokio::test]
async fn json_schema_mode_sends_the_answer_schema() {
    let server = MockServer::start(vec![ok(fixture("llamacpp_schema.json"))]).await;
    let client = LlmClient::new(LlmConfig {
        json_schema: true,
        api_key: None,
        ..config(server.base_url())
    })
    .unwrap();
    let c = client.complete(&prompt()).await.unwrap();
    let seen = server.seen();
    assert!(seen[0].header("authorization").is_none());
    let format = &seen[0].json()["response_format"];
    assert_eq!(format["type"], "json_schema");
    assert_eq!(format["json_schema"]["strict"], true);
    assert!(format["json_schema"]["name"].is_string());
    assert_eq!(format["json_schema"]["schema"], answer_schema());
    let r = read_letters(&c);
    assert!((r[0].as_ref().unwrap().covered_mass - 0.6).abs() < 1e-6);
}

#[tokio::test]
async fn llama_slots_pin_predictions_and_rule_writes_and_letters_shorten_the_schema() {
    use lams::llm::schema::{AnswerForm, answer_schema_in};
    let replies = vec![
        ok(fixture("llamacpp_schema.json")),
        ok(fixture("llamacpp_schema.json")),
        ok(fixture("llamacpp_schema.json")),
    ];
    let server = MockServer::start(replies).await;
    let pinned = LlmClient::new(LlmConfig {
        json_schema: true,
        llama_slots: true,
        answer_form: AnswerForm::Letters,
        api_key: None,
        ..config(server.base_url())
    })
    .unwrap();
    pinned.complete(&prompt()).await.unwrap();
    pinned.complete_plain(&prompt(), 600).await.unwrap();
    let plain = LlmClient::new(LlmConfig {
        api_key: None,
        ..config(server.base_url())
    })
    .unwrap();
    plain.complete(&prompt()).await.unwrap();
    let seen = server.seen();
    let (prediction, rules, other) = (seen[0].json(), seen[1].json(), seen[2].json());
    assert_eq!(prediction["id_slot"], 0);
    assert_eq!(rules["id_slot"], 1);
    assert!(other.get("id_slot").is_none(), "only for llama-server");
    assert_eq!(
        prediction["response_format"]["json_schema"]["schema"],
        answer_schema_in(AnswerForm::Letters)
    );
    assert_eq!(
        prediction["response_format"]["json_schema"]["schema"]["properties"]["Group 2"]["enum"],
        serde_json::json!(["A", "B", "C", "D"])
    );
    assert!(rules.get("response_format").is_none());
}

#[tokio::test]
async fn a_warming_asks_one_token_in_the_predictions_slot_and_only_when_set() {
    use lams::core::prompt::Prompt;
    use lams::llm::predict::warm;
    let server = MockServer::start(vec![ok(fixture("llamacpp_schema.json"))]).await;
    let prefix = Prompt {
        system: "You help a person who drives a robot arm.\n1. A rule.\n".into(),
        user: String::new(),
    };
    let off = LlmClient::new(LlmConfig {
        json_schema: true,
        llama_slots: true,
        api_key: None,
        ..config(server.base_url())
    })
    .unwrap();
    assert!(warm(&off, &prefix).await.unwrap().is_none());
    assert!(server.seen().is_empty(), "nothing sent without warm_cache");
    let on = LlmClient::new(LlmConfig {
        warm_cache: true,
        ..off.config().clone()
    })
    .unwrap();
    let answer = warm(&on, &prefix).await.unwrap().expect("sent");
    assert!(answer.usage.is_some());
    let seen = server.seen();
    assert_eq!(seen.len(), 1);
    let body = seen[0].json();
    assert_eq!(
        body["id_slot"], 0,
        "the predictions' slot, whose cache it fills"
    );
    assert_eq!(body["max_tokens"], 1);
    assert_eq!(body["messages"][0]["role"], "system");
    assert_eq!(body["messages"][0]["content"], prefix.system.as_str());
    assert_eq!(body["messages"][1]["content"], "");
    for field in ["logprobs", "top_logprobs", "response_format"] {
        assert!(body.get(field).is_none(), "{field}: the answer is not read");
    }
}

#[tokio::test]
async fn a_failed_warming_is_not_retried() {
    use lams::core::prompt::Prompt;
    let server = MockServer::start(vec![
        status(503, "loading model"),
        ok(fixture("llamacpp_schema.json")),
    ])
    .await;
    let client = LlmClient::new(LlmConfig {
        warm_cache: true,
        api_key: None,
        ..config(server.base_url())
    })
    .unwrap();
    assert!(client.config().max_retries > 0, "predictions would retry");
    let prefix = Prompt {
        system: "You help a person who drives a robot arm.\n".into(),
        user: String::new(),
    };
    let e = lams::llm::predict::warm(&client, &prefix)
        .await
        .unwrap_err();
    assert!(matches!(e, LlmError::Status { .. }), "{e:?}");
    assert_eq!(
        server.seen().len(),
        1,
        "one attempt: it costs nothing to miss"
    );
}

#[tokio::test]
async fn a_slow_server_times_out_without_retrying() {
    let server = MockServer::start(vec![Reply::Delay(
        Duration::from_secs(3),
        Box::new(ok("{}")),
    )])
    .await;
    let client = LlmClient::new(LlmConfig {
        request_timeout: Duration::from_millis(300),
        ..config(server.base_url())
    })
    .unwrap();
    let t = Instant::now();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert!(matches!(e, LlmError::Timeout { .. }), "{e:?}");
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    assert!(e.to_string().contains("did not answer within"), "{e}");
    assert_eq!(server.seen().len(), 1);
    assert_no_key(&e);
}

#[tokio::test]
async fn connection_refused_is_retried_then_explained() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let base = format!("http://127.0.0.1:{port}/v1");
    let client = LlmClient::new(config(base.clone())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    match &e {
        LlmError::Connect { url, attempts, .. } => {
            assert_eq!(url, &base);
            assert_eq!(*attempts, 3);
        }
        other => panic!("{other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains(&base) && msg.contains("is the server running"),
        "{msg}"
    );
    assert_no_key(&e);
}

#[tokio::test]
async fn a_500_is_retried_then_succeeds() {
    let server = MockServer::start(vec![
        status(500, r#"{"error":{"message":"CUDA out of memory"}}"#),
        ok(fixture("vllm.json")),
    ])
    .await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let c = client.complete(&prompt()).await.unwrap();
    assert_eq!(c.attempts, 2);
    assert_eq!(server.seen().len(), 2);
    assert!(read_letters(&c).iter().all(Result::is_ok));
}

#[tokio::test]
async fn persistent_5xx_ends_in_a_status_error_with_an_excerpt() {
    let server = MockServer::start(vec![
        status(503, "loading model"),
        status(503, "loading model"),
        status(503, "loading model"),
    ])
    .await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert_eq!(
        e,
        LlmError::Status {
            status: 503,
            excerpt: "loading model".into(),
            attempts: 3
        }
    );
    assert!(e.to_string().contains("HTTP 503"), "{e}");
}

#[tokio::test]
async fn a_429_waits_for_retry_after_then_succeeds() {
    let server = MockServer::start(vec![
        Reply::Http {
            status: 429,
            headers: vec![("Retry-After", "1".into())],
            body: br#"{"error":{"message":"Rate limit reached"}}"#.to_vec(),
        },
        ok(fixture("openai.json")),
    ])
    .await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let c = client.complete(&prompt()).await.unwrap();
    assert_eq!(c.attempts, 2);
    let seen = server.seen();
    let gap = seen[1].at - seen[0].at;
    assert!(
        gap >= Duration::from_millis(950) && gap < Duration::from_millis(1600),
        "{gap:?}"
    );
    assert!(c.latency >= Duration::from_millis(950));
}

#[tokio::test]
async fn a_429_that_persists_or_asks_too_long_a_wait_is_rate_limited() {
    let limited = |after: &str| Reply::Http {
        status: 429,
        headers: vec![("Retry-After", after.into())],
        body: b"slow down".to_vec(),
    };
    let server = MockServer::start(vec![limited("0"), limited("0"), limited("0")]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert!(
        matches!(e, LlmError::RateLimited { attempts: 3, .. }),
        "{e:?}"
    );

    // Two minutes is past the cap: fail at once and say how long the server wants.
    let server = MockServer::start(vec![limited("120")]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let t = Instant::now();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert!(t.elapsed() < Duration::from_millis(500));
    assert_eq!(
        e,
        LlmError::RateLimited {
            attempts: 1,
            retry_after: Some(Duration::from_secs(120))
        }
    );
    assert!(e.to_string().contains("120s"), "{e}");
}

#[tokio::test]
async fn other_4xx_are_not_retried_and_the_echoed_key_is_redacted() {
    let server = MockServer::start(vec![status(
        401,
        format!(r#"{{"error":{{"message":"Incorrect API key provided: {KEY}"}}}}"#),
    )])
    .await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert!(
        matches!(
            e,
            LlmError::Status {
                status: 401,
                attempts: 1,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("check the API key"), "{e}");
    assert!(
        e.to_string().contains("Incorrect API key provided: ***"),
        "{e}"
    );
    assert_no_key(&e);
    assert_eq!(server.seen().len(), 1);
}

#[tokio::test]
async fn malformed_json_is_an_error_with_a_reason() {
    let server = MockServer::start(vec![ok(r#"{"choices": [{"message": "#)]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    match &e {
        LlmError::MalformedJson { reason } => assert!(reason.contains("EOF"), "{reason}"),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("not chat-completions JSON"));
    assert_eq!(server.seen().len(), 1);
}

#[tokio::test]
async fn an_answer_without_choices_or_logprobs() {
    let server = MockServer::start(vec![
        ok(r#"{"object":"chat.completion","choices":[]}"#),
        ok(fixture("no_logprobs.json")),
    ])
    .await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert_eq!(e, LlmError::NoChoices { message: None });
    let c = client.complete(&prompt()).await.unwrap();
    assert!(c.tokens.is_empty());
    assert!(
        read_letters(&c)
            .iter()
            .all(|g| g.as_ref().is_ok_and(|g| g.from_text_only))
    );
}

#[tokio::test]
async fn a_hang_up_before_the_answer_is_retried() {
    let server = MockServer::start(vec![Reply::HangUp, ok(fixture("ollama.json"))]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let c = client.complete(&prompt()).await.unwrap();
    assert_eq!(c.attempts, 2);
}

#[tokio::test]
async fn a_10_mb_body_is_refused_whether_announced_or_streamed() {
    for chunked in [false, true] {
        let server = MockServer::start(vec![Reply::Flood {
            len: 10 * 1024 * 1024,
            chunked,
        }])
        .await;
        let client = LlmClient::new(config(server.base_url())).unwrap();
        let e = client.complete(&prompt()).await.unwrap_err();
        assert_eq!(
            e,
            LlmError::BodyTooLarge {
                limit: 4 * 1024 * 1024
            },
            "chunked: {chunked}"
        );
        assert_eq!(server.seen().len(), 1);
    }
}

#[tokio::test]
async fn plain_calls_ask_for_no_logprobs() {
    let server = MockServer::start(vec![ok(
        r#"{"choices":[{"message":{"content":"1. Pitch up before grasping."},"finish_reason":"stop"}]}"#,
    )])
    .await;
    let client = LlmClient::new(LlmConfig {
        json_schema: true,
        ..config(server.base_url())
    })
    .unwrap();
    let c = client.complete_plain(&prompt(), 400).await.unwrap();
    assert_eq!(c.text, "1. Pitch up before grasping.");
    let body = server.seen()[0].json();
    assert_eq!(body["max_tokens"], 400);
    assert!(body.get("logprobs").is_none() && body.get("response_format").is_none());
}

#[tokio::test]
async fn an_exhausted_quota_is_not_waited_out() {
    let body = format!(
        r#"{{"error":{{"message":"You exceeded your current quota, please check your plan and billing details. {}","type":"insufficient_quota","code":"insufficient_quota"}}}}"#,
        "x".repeat(300)
    );
    let server = MockServer::start(vec![status(429, body)]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    assert!(
        matches!(
            e,
            LlmError::Status {
                status: 429,
                attempts: 1,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("exceeded your current quota"), "{e}");
    assert_eq!(server.seen().len(), 1);
}

#[tokio::test]
async fn a_huge_error_body_still_gives_an_excerpt() {
    let body = format!("upstream failed {}", "!".repeat(2 * 1024 * 1024));
    let server = MockServer::start(vec![status(400, body)]).await;
    let client = LlmClient::new(config(server.base_url())).unwrap();
    let e = client.complete(&prompt()).await.unwrap_err();
    match &e {
        LlmError::Status {
            status: 400,
            excerpt,
            ..
        } => {
            assert!(excerpt.starts_with("upstream failed"), "{excerpt}");
            assert!(excerpt.chars().count() <= 201);
        }
        other => panic!("{other:?}"),
    }
}
