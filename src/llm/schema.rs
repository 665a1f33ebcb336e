//! The JSON schema of the answer the prompt asks for: one object whose keys "Group 1" … "Group 4"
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

/// What the schema lets each group's value be: the published `"<letter>: <label>"`, or the
/// letter alone (`"C"`), which is shorter (34 answer tokens against 45 with SmolLM2's
/// tokenizer). The letter comes first in both, so the probabilities are read at the same
/// place; they may differ a little, since what the answer wrote before a group differs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AnswerForm {
    #[default]
    Full,
    Letters,
}

/// The answer's JSON schema (the `schema` inside `response_format.json_schema`), in the
/// published form.
pub fn answer_schema() -> Value {
    answer_schema_in(AnswerForm::Full)
}

/// The answer's JSON schema in `form`.
pub fn answer_schema_in(form: AnswerForm) -> Value {
    let mut properties = Map::new();
    for d in Direction::ALL {
        let options: Vec<String> = match form {
            AnswerForm::Full => group_options(d),
            AnswerForm::Letters => d.group().iter().map(|a| a.letter().to_string()).collect(),
        };
        properties.insert(group_key(d), json!({ "type": "string", "enum": options }));
    }
    let required: Vec<String> = Direction::ALL.into_iter().map(group_key).collect();
    json!({
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

/// The whole `response_format` request field for [`answer_schema_in`] `form`.
pub fn answer_response_format(form: AnswerForm) -> Value {
    json!({
        "type": "json_schema",
        "json_schema": {
            "name": ANSWER_SCHEMA_NAME,
            "strict": true,
            "schema": answer_schema_in(form),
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
        let letters = answer_schema_in(AnswerForm::Letters);
        assert_eq!(
            letters["properties"]["Group 1"]["enum"],
            json!(["A", "B", "C", "D"])
        );
        assert_eq!(
            letters["properties"]["Group 4"]["enum"],
            json!(["A", "B", "C"])
        );
        assert_eq!(letters["required"], s["required"]);
    }
}
