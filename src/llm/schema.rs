//! The JSON schema of the answer METHOD asks for: one object whose keys "Group 1" … "Group 4"
//! each hold one of that group's options, written exactly as `"<letter>: <label>"`. Sent as
//! `response_format` so grammar-constrained servers (llama.cpp, vLLM, OpenAI's strict mode)
//! can only produce a valid answer.

use crate::core::Direction;
use serde_json::{Map, Value, json};

/// The schema's name in `response_format.json_schema.name`.
pub const ANSWER_SCHEMA_NAME: &str = "mode_answer";

/// `"Group k"`, the key of direction `d`'s group in prompts and answers.
pub fn group_key(d: Direction) -> String {
    format!("Group {}", d.group_number())
}

/// The options of direction `d`'s group as the answer writes them, in group order
/// (`"A: Move forward"`, …).
pub fn group_options(d: Direction) -> Vec<String> {
    d.group()
        .iter()
        .map(|a| format!("{}: {}", a.letter(), a.label()))
        .collect()
}

/// The answer's JSON schema (the `schema` inside `response_format.json_schema`).
pub fn answer_schema() -> Value {
    let mut properties = Map::new();
    for d in Direction::ALL {
        properties.insert(
            group_key(d),
            json!({ "type": "string", "enum": group_options(d) }),
        );
    }
    let required: Vec<String> = Direction::ALL.into_iter().map(group_key).collect();
    json!({
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

/// The whole `response_format` request field for [`answer_schema`].
pub fn answer_response_format() -> Value {
    json!({
        "type": "json_schema",
        "json_schema": {
            "name": ANSWER_SCHEMA_NAME,
            "strict": true,
            "schema": answer_schema(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_lists_each_groups_options_in_order() {
        let s = answer_schema();
        assert_eq!(
            s["properties"]["Group 1"]["enum"],
            json!([
                "A: Move forward",
                "B: Move up",
                "C: Pitch up",
                "D: Open gripper"
            ])
        );
        assert_eq!(
            s["properties"]["Group 4"]["enum"],
            json!(["A: Move right", "B: Roll right", "C: Yaw right"])
        );
        assert_eq!(s["required"].as_array().unwrap().len(), 4);
        assert_eq!(s["additionalProperties"], false);
    }
}
