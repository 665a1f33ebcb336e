//! Letter probabilities read from recorded response shapes of OpenAI, llama.cpp (free text, a
//! JSON-schema grammar, post-sampling probabilities), vLLM and Ollama, checked against values
//! worked out by hand from each fixture's alternatives; and the answer faults a server can send.

use lams::core::{Action, Direction};
use lams::llm::{Completion, GroupReading, ReadError, parse_answer, read_letters};

fn fixture(name: &str) -> Completion {
    let path = format!("{}/tests/fixtures/llm/{name}", env!("CARGO_MANIFEST_DIR"));
    let body = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Completion::from_json(&body).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// `linear` holds the hand-worked mass of each of the group's letters (A, B, …) before
/// renormalising; their sum is the covered mass.
#[track_caller]
fn check(reading: &Result<GroupReading, ReadError>, d: Direction, chosen: Action, linear: &[f64]) {
    let r = reading.as_ref().unwrap_or_else(|e| panic!("{d}: {e}"));
    assert_eq!(r.direction, d);
    assert_eq!(r.chosen, chosen, "{d}");
    assert!(!r.from_text_only, "{d}");
    let covered: f64 = linear.iter().sum();
    assert!(
        (r.covered_mass - covered).abs() < 1e-6,
        "{d}: covered {} vs {covered}",
        r.covered_mass
    );
    assert_eq!(r.probabilities.len(), d.group().len());
    for ((action, p), (want_action, m)) in r.probabilities.iter().zip(d.group().iter().zip(linear))
    {
        assert_eq!(action, want_action);
        let want = m / covered;
        assert!((p - want).abs() < 1e-6, "{d} {action}: {p} vs {want}");
    }
    let total: f64 = r.probabilities.iter().map(|(_, p)| p).sum();
    assert!((total - 1.0).abs() < 1e-9);
}

use Direction::{Down, Left, Right, Up};

#[test]
fn openai_top_logprobs_with_unlisted_markers() {
    let c = fixture("openai.json");
    let r = read_letters(&c);
    // E is no letter of group 1; "Open" at -9999 is nothing.
    check(&r[0], Up, Action::PitchUp, &[0.1, 0.25, 0.6, 0.03]);
    // "Close" is a word, not the letter C.
    check(&r[1], Down, Action::PitchDown, &[0.0, 0.05, 0.7, 0.2]);
    // D is no letter of group 3.
    check(&r[2], Left, Action::MoveLeft, &[0.5, 0.1, 0.3]);
    check(&r[3], Right, Action::MoveRight, &[0.9, 0.04, 0.05]);
    let u = c.usage.unwrap();
    assert_eq!((u.prompt_tokens, u.cached_tokens), (812, Some(768)));
    assert_eq!(c.finish_reason.as_deref(), Some("stop"));
}

#[test]
fn llama_cpp_free_text_in_fences_with_quote_glued_letters() {
    let c = fixture("llamacpp_free_text.json");
    assert!(c.text.starts_with("Here is the mapping"));
    let r = read_letters(&c);
    // ' "' alone spells no letter; ' "b' is lower case; ' "Close' is a word.
    check(&r[0], Up, Action::MoveUp, &[0.1, 0.55, 0.3, 0.0]);
    check(&r[1], Down, Action::MoveDown, &[0.0, 0.8, 0.0, 0.1]);
    check(&r[2], Left, Action::YawLeft, &[0.0, 0.35, 0.6]);
    // The chosen token is not among the listed alternatives: it counts with its own logprob.
    check(&r[3], Right, Action::YawRight, &[0.1, 0.2, 0.65]);
    assert_eq!(c.usage.unwrap().cached_tokens, Some(600));
    assert_eq!(c.server_timings.as_ref().unwrap()["cache_n"], 600);
}

#[test]
fn llama_cpp_schema_grammar_alternatives_hold_invalid_tokens() {
    let c = fixture("llamacpp_schema.json");
    let r = read_letters(&c);
    // C, " C" and "\"C" all spell C; "{", "E" and "Close" are dropped: covered 0.6.
    check(&r[0], Up, Action::PitchUp, &[0.0, 0.1, 0.5, 0.0]);
    check(&r[1], Down, Action::CloseGripper, &[0.0, 0.0, 0.1, 0.5]);
    check(&r[2], Left, Action::RollLeft, &[0.2, 0.45, 0.0]);
    // "Cap" is a word.
    check(&r[3], Right, Action::RollRight, &[0.0, 0.7, 0.2]);
}

#[test]
fn llama_cpp_post_sampling_linear_probs() {
    let c = fixture("llamacpp_post_sampling.json");
    let r = read_letters(&c);
    check(&r[0], Up, Action::MoveForward, &[0.7, 0.2, 0.1, 0.0]);
    check(&r[1], Down, Action::MoveBackward, &[1.0, 0.0, 0.0, 0.0]);
    check(&r[2], Left, Action::RollLeft, &[0.4, 0.6, 0.0]);
    check(&r[3], Right, Action::RollRight, &[0.2, 0.5, 0.3]);
}

#[test]
fn vllm_compact_json() {
    let c = fixture("vllm.json");
    let r = read_letters(&c);
    check(&r[0], Up, Action::OpenGripper, &[0.2, 0.0, 0.25, 0.5]);
    check(&r[1], Down, Action::CloseGripper, &[0.0, 0.1, 0.0, 0.9]);
    check(&r[2], Left, Action::MoveLeft, &[0.6, 0.0, 0.4]);
    check(&r[3], Right, Action::MoveRight, &[0.6, 0.3, 0.0]);
    assert_eq!(c.usage.unwrap().cached_tokens, None);
}

#[test]
fn ollama_without_alternatives_gives_the_chosen_letter_its_own_mass() {
    let c = fixture("ollama.json");
    let r = read_letters(&c);
    // No top_logprobs: the chosen letter gets probability 1, covered mass is its own
    // probability. Group 2's letter token has only `bytes`, no `token`.
    for (i, (chosen, covered)) in [
        (Action::PitchUp, 0.8),
        (Action::PitchDown, 0.9),
        (Action::MoveLeft, 1.0),
        (Action::MoveRight, 0.7),
    ]
    .into_iter()
    .enumerate()
    {
        let d = Direction::ALL[i];
        let r = r[i].as_ref().unwrap();
        assert_eq!(r.chosen, chosen);
        assert!(!r.from_text_only);
        assert!(
            (r.covered_mass - covered).abs() < 1e-6,
            "{d}: {}",
            r.covered_mass
        );
        assert_eq!(r.probability(chosen), 1.0);
        assert_eq!(r.ranked()[0], (chosen, 1.0));
    }
}

#[test]
fn no_logprobs_falls_back_to_the_text_and_says_so() {
    let c = fixture("no_logprobs.json");
    assert!(c.tokens.is_empty());
    let r = read_letters(&c);
    let up = r[0].as_ref().unwrap();
    assert!(up.from_text_only);
    assert_eq!(up.chosen, Action::PitchUp);
    assert_eq!(up.probability(Action::PitchUp), 1.0);
    assert_eq!(up.probability(Action::MoveUp), 0.0);
    assert!(r.iter().all(|g| g.as_ref().is_ok_and(|g| g.from_text_only)));
}

#[test]
fn missing_group_is_its_own_error() {
    let c = fixture("missing_group.json");
    let r = read_letters(&c);
    assert!(r[0].is_ok() && r[1].is_ok() && r[2].is_ok());
    assert_eq!(r[3], Err(ReadError::MissingGroup { group: 4 }));
    let msg = r[3].as_ref().unwrap_err().to_string();
    assert!(msg.contains("Group 4") && msg.contains("right"), "{msg}");
}

#[test]
fn invalid_letter_is_its_own_error() {
    let c = fixture("invalid_letter.json");
    let r = read_letters(&c);
    assert_eq!(
        r[2],
        Err(ReadError::InvalidLetter {
            group: 3,
            letter: 'D'
        })
    );
    assert!(r[0].is_ok() && r[1].is_ok() && r[3].is_ok());
    assert_eq!(
        parse_answer(&c.text)[2],
        Err(ReadError::InvalidLetter {
            group: 3,
            letter: 'D'
        })
    );
}

#[test]
fn truncated_answer_reads_what_is_there() {
    let c = fixture("truncated.json");
    assert_eq!(c.finish_reason.as_deref(), Some("length"));
    let r = read_letters(&c);
    check(&r[0], Up, Action::PitchUp, &[0.0, 0.4, 0.6, 0.0]);
    // Group 2's letter made it before the cut.
    assert_eq!(r[1].as_ref().unwrap().chosen, Action::PitchDown);
    assert_eq!(r[2], Err(ReadError::Truncated { group: 3 }));
    assert_eq!(r[3], Err(ReadError::Truncated { group: 4 }));
    assert!(
        r[3].as_ref()
            .unwrap_err()
            .to_string()
            .contains("max_tokens")
    );
}

#[test]
fn text_split_mid_character_still_lines_up() {
    // "é" comes as two byte-tokens (OpenAI writes their text as `bytes:\x..`); the letter's
    // position in the joined tokens must still be found.
    let body = r#"{"choices":[{"message":{"content":"Voilà: {\"Group 1\": \"B: Move up\"}"},
        "logprobs":{"content":[
          {"token":"Voil","logprob":0,"bytes":[86,111,105,108]},
          {"token":"bytes:\\xc3","logprob":0,"bytes":[195]},
          {"token":"bytes:\\xa0","logprob":0,"bytes":[160]},
          {"token":": {\"","logprob":0},
          {"token":"Group 1","logprob":0},
          {"token":"\": \"","logprob":0},
          {"token":"B","logprob":-0.2231435513142097,"top_logprobs":[
             {"token":"B","logprob":-0.2231435513142097},{"token":"A","logprob":-1.6094379124341003}]},
          {"token":": Move up\"}","logprob":0}]}}]}"#;
    let c = Completion::from_json(body.as_bytes()).unwrap();
    let r = read_letters(&c);
    check(&r[0], Up, Action::MoveUp, &[0.2, 0.8, 0.0, 0.0]);
    assert_eq!(r[1], Err(ReadError::MissingGroup { group: 2 }));
}

#[test]
fn every_fixture_parses_and_no_reading_panics() {
    let dir = format!("{}/tests/fixtures/llm", env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let body = std::fs::read(&path).unwrap();
        let c = Completion::from_json(&body).unwrap();
        let _ = read_letters(&c);
        // Every prefix of the text is some truncated answer.
        for end in (0..c.text.len()).filter(|i| c.text.is_char_boundary(*i)) {
            let _ = parse_answer(&c.text[..end]);
        }
        n += 1;
    }
    assert!(n >= 10);
}

/// A small deterministic generator, so the test needs no dependency and repeats exactly.
struct Lcg(u64);

impl Lcg {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

#[test]
fn any_token_split_reads_the_same_letters_as_the_text() {
    let texts = [
        fixture("openai.json").text,
        fixture("llamacpp_free_text.json").text,
        fixture("vllm.json").text,
        fixture("truncated.json").text,
        "Sure: ```json\n{ \"group 3\":'B: Roll left', \"Group 1\" : \" D: Open gripper\"}```"
            .to_owned(),
    ];
    let mut rng = Lcg(7);
    for text in &texts {
        let want = parse_answer(text);
        for _ in 0..200 {
            // Cut the text at random character boundaries into tokens.
            let mut tokens = Vec::new();
            let mut rest = text.as_str();
            while !rest.is_empty() {
                let mut n = 1 + rng.below(6);
                while n < rest.len() && !rest.is_char_boundary(n) {
                    n += 1;
                }
                let n = n.min(rest.len());
                tokens.push(serde_json::json!({"token": &rest[..n], "logprob": -0.1}));
                rest = &rest[n..];
            }
            let body = serde_json::json!({"choices": [{
                "message": {"content": text},
                "logprobs": {"content": tokens},
            }]});
            let c = Completion::from_json(body.to_string().as_bytes()).unwrap();
            let got = read_letters(&c);
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(
                    g.as_ref().map(|r| r.chosen),
                    w.as_ref().map(|a| *a),
                    "{text:?}"
                );
                if let Ok(r) = g {
                    // The letter's token spells the letter, so it carries its own mass.
                    assert!((r.covered_mass - (-0.1f64).exp()).abs() < 1e-9, "{r:?}");
                }
            }
        }
    }
}
