//! The rule writer's reply as it becomes learned rules (`parse_rules`, the LAMS method's
//! `on_rules_written`): prose, numbered and bulleted lists, Markdown, JSON echoes, the
//! examples it was shown copied back. The input is the reply, then after a NUL byte the
//! examples' text the writer was shown. Every rule kept is one line, tidy, not empty, at most
//! `max` of them, none twice.
#![no_main]
lams_fuzz::capped!();

use lams::core::learning::{parse_rules, rule_identity};

const MAX_RULES: usize = 12;

fuzz_target!(|data: &[u8]| {
    let (reply, given) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    // The reply reaches lams as a JSON string: text, never bytes that are not UTF-8.
    let (Ok(reply), Ok(given)) = (std::str::from_utf8(reply), std::str::from_utf8(given)) else {
        return;
    };
    let rules = parse_rules(reply, MAX_RULES, given);
    assert!(rules.len() <= MAX_RULES, "{} rules kept", rules.len());
    let mut seen = Vec::new();
    for r in &rules {
        assert!(!r.trim().is_empty(), "an empty rule kept: {rules:?}");
        assert!(!r.contains('\n'), "a rule of two lines: {r:?}");
        let key = rule_identity(r);
        assert!(!seen.contains(&key), "a rule kept twice: {rules:?}");
        seen.push(key);
    }
});
