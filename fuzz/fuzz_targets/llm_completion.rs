//! The LLM server's reply as lams reads it: the body parsed as a chat completion in each
//! server's shape (`Completion::from_json`: OpenAI, llama.cpp's `probs`, vLLM, Ollama), the
//! prediction made from it (`to_prediction`: the letters and their token probabilities, per
//! group), the answer read from its text alone (`parse_answer`), and the text read as the rule
//! writer's reply (`parse_rules`), as the mode request and the rule-writing request use them.
#![no_main]
lams_fuzz::capped!();

use lams::core::Mode;
use lams::core::learning::parse_rules;
use lams::core::selection::{SelectionConfig, select};
use lams::llm::predict::to_prediction;
use lams::llm::{Completion, parse_answer};

fuzz_target!(|data: &[u8]| {
    let Ok(c) = Completion::from_json(data) else {
        return;
    };
    let p = to_prediction(&c);
    for d in p.distributions.iter().flatten() {
        assert!(
            d.iter()
                .all(|(_, prob)| prob.is_finite() && (0.0..=1.0 + 1e-9).contains(prob)),
            "a letter's probability out of [0, 1]: {d:?}"
        );
    }
    // The mode it turns into, fresh and right after each direction's first action ran.
    let cfg = SelectionConfig::default();
    let (mode, _) = select(&Mode::TRANSLATE, &p.distributions, &[None; 4], &cfg);
    let executed = lams::core::Direction::ALL.map(|d| mode.get(d));
    let _ = select(&mode, &p.distributions, &executed, &cfg);
    let _ = parse_answer(&c.text);
    let _ = parse_rules(&c.text, 12, "");
});
