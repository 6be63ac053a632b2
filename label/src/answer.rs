//! The prompt and the reading of a model's answer.

use amg_engine::observation::Label;

/// The paper's prompt, word for word (Saito et al., RCAR 2025, Table I).
pub const DEFAULT_PROMPT: &str = "You are an expert on robot drivability. The given image was taken by a camera placed in front of the robot. Analyze if there are any crowds in this image that would be an obstacle to the robot's traveling. If a crowd is determined to be present, return \"crowd\"; otherwise, return \"free\".";

/// Words that make a prose answer's meaning depend on more than its label word.
const NEGATIONS: [&str; 9] = [
    "no", "not", "none", "without", "isn't", "aren't", "isnt", "arent", "neither",
];

/// Reads an answer strictly as to meaning and leniently as to form: `crowd`, `Crowd.`,
/// `"free"`, `{"label": "free"}`, a fenced JSON block, or prose that names exactly one of
/// the two labels (`crowd`/`crowds`/`crowded`, `free`) with no negation anywhere in it.
/// Anything else (both labels, neither, a negation, an empty answer) is
/// [`Label::Unknown`].
pub fn parse_answer(raw: &str) -> Label {
    let text = strip_fence(raw.trim());
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(text) {
        return match &v {
            serde_json::Value::String(s) => word_label(s).unwrap_or(Label::Unknown),
            serde_json::Value::Object(map) => ["label", "answer", "result", "class"]
                .iter()
                .find_map(|k| map.get(*k))
                .and_then(|v| v.as_str())
                .and_then(word_label)
                .unwrap_or(Label::Unknown),
            _ => Label::Unknown,
        };
    }
    if let Some(l) = word_label(text) {
        return l;
    }
    let words: Vec<String> = text
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(|w| w.to_lowercase())
        .collect();
    if words.iter().any(|w| NEGATIONS.contains(&w.as_str())) {
        return Label::Unknown;
    }
    let crowd = words
        .iter()
        .any(|w| matches!(w.as_str(), "crowd" | "crowds" | "crowded"));
    let free = words.iter().any(|w| w == "free");
    match (crowd, free) {
        (true, false) => Label::Crowd,
        (false, true) => Label::Free,
        _ => Label::Unknown,
    }
}

/// The label of an answer that is nothing but the label, give or take quotes, case,
/// punctuation and markdown emphasis.
fn word_label(s: &str) -> Option<Label> {
    let w = s
        .trim()
        .trim_matches(|c: char| !c.is_alphanumeric())
        .to_lowercase();
    match w.as_str() {
        "crowd" => Some(Label::Crowd),
        "free" => Some(Label::Free),
        _ => None,
    }
}

/// The inside of a ```` ``` ```` fenced block (with or without a language tag), or the text.
fn strip_fence(s: &str) -> &str {
    let Some(rest) = s.strip_prefix("```") else {
        return s;
    };
    let Some(body) = rest.strip_suffix("```") else {
        return s;
    };
    let body = body.trim_start_matches(|c: char| c.is_ascii_alphanumeric());
    body.trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forms_of_a_label_are_read() {
        for (raw, want) in [
            ("crowd", Label::Crowd),
            ("Crowd.", Label::Crowd),
            ("\"free\"", Label::Free),
            ("  FREE\n", Label::Free),
            ("**crowd**", Label::Crowd),
            ("{\"label\": \"crowd\"}", Label::Crowd),
            ("{\"label\":\"Free\"}", Label::Free),
            ("```json\n{\"label\": \"free\"}\n```", Label::Free),
            ("\"crowd\"", Label::Crowd),
            (
                "The image shows a crowd blocking the corridor.",
                Label::Crowd,
            ),
            ("Answer: free", Label::Free),
            ("The path is crowded.", Label::Crowd),
        ] {
            assert_eq!(parse_answer(raw), want, "{raw:?}");
        }
    }

    #[test]
    fn anything_else_is_unknown() {
        for raw in [
            "",
            "maybe",
            "crowd or free",
            "There is no crowd.",
            "not crowd",
            "The way is not free.",
            "{\"label\": \"busy\"}",
            "{\"label\": 1}",
            "[\"crowd\"]",
            "{\"other\": \"crowd\"}",
            "I cannot tell from this image.",
            "crowdfunding",
        ] {
            assert_eq!(parse_answer(raw), Label::Unknown, "{raw:?}");
        }
    }

    #[test]
    fn the_default_prompt_is_the_papers() {
        assert!(DEFAULT_PROMPT.starts_with("You are an expert on robot drivability."));
        assert!(DEFAULT_PROMPT.ends_with("otherwise, return \"free\"."));
        assert_eq!(DEFAULT_PROMPT.split_whitespace().count(), 52);
    }
}
