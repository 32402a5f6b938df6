//! Syntax errors in the file's own words: the `ron` crate's messages name Rust types
//! (`StationSpec`, `AgentsMode`) and miss the usual cause (`Buffer(2)` gives "invalid std
//! identifier"); this module says what the schema expects, from the error and the text before
//! it. Shared by scenarios and training configs, each with its own table of names.

use ron::error::{Error, SpannedError};

/// The schema's words for the Rust types behind a file: `(type name, what a reader calls it)`.
pub type Words = [(&'static str, &'static str)];

/// The scenario's types, as the messages name them.
pub const SCENARIO_WORDS: &Words = &[
    ("Scenario", "the scenario"),
    ("ScenarioSpec", "the scenario"),
    ("StationSpec", "a station"),
    ("StationKindSpec", "station kind"),
    ("RobotSpec", "a robot"),
    ("TypeSpec", "a type"),
    ("StepSpec", "a route step"),
    ("LinkSpec", "a link"),
    ("DistSpec", "distribution"),
    ("LimitsSpec", "limits"),
    ("RewardSpec", "reward"),
    ("OrderedMap", "a map"),
];

/// How each enum of a scenario is written, for "expected one of".
const FORMS: &[(&str, &str)] = &[
    ("StationKindSpec", "`Source`, `Machine`, `Buffer(capacity: N)` or `Sink`"),
    (
        "DistSpec",
        "`Fixed(s)`, `Uniform(low, high)`, `Triangular(low, mode, high)`, `Normal(mean, sd)` or `Exponential(mean)`",
    ),
];

fn word(words: &Words, rust: &str) -> String {
    words.iter().find(|(r, _)| *r == rust).map_or_else(|| format!("`{rust}`"), |(_, w)| (*w).to_owned())
}

fn list(items: &[&str]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("`{s}`")).collect();
    match quoted.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => quoted.join(""),
    }
}

/// What stands just before the error on its line: the field or map key whose value is being
/// read, or the variant whose parenthesis is open.
#[derive(Debug, PartialEq)]
enum Context<'a> {
    Field(&'a str),
    MapKey,
    Open(&'a str),
    None,
}

fn context(before: &str) -> Context<'_> {
    let value_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '+' | '_');
    let t = before.trim_end_matches(value_char).trim_end();
    if let Some(t) = t.strip_suffix(':') {
        let t = t.trim_end();
        if t.ends_with('"') {
            return Context::MapKey;
        }
        let start = t.rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).map_or(0, |i| i + 1);
        return if start < t.len() { Context::Field(&t[start..]) } else { Context::None };
    }
    if let Some(t) = t.strip_suffix('(') {
        let t = t.trim_end();
        let start = t.rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).map_or(0, |i| i + 1);
        if start < t.len() {
            return Context::Open(&t[start..]);
        }
    }
    Context::None
}

/// The text of `src` on `line` (1-based) before `col` (1-based, in characters), and the
/// character at `col`.
fn around(src: &str, line: usize, col: usize) -> (&str, Option<char>) {
    let text = src.lines().nth(line.saturating_sub(1)).unwrap_or("");
    let cut = text.char_indices().nth(col.saturating_sub(1)).map_or(text.len(), |(i, _)| i);
    (&text[..cut], text[cut..].chars().next())
}

/// The largest value of a whole-number field, for "out of range".
fn int_max(field: &str) -> &'static str {
    match field {
        "capacity" => "4294967295",
        _ => "18446744073709551615",
    }
}

/// `e` in the schema's words, lowercase, with no Rust type name.
pub fn describe(e: &SpannedError, src: &str, words: &Words) -> String {
    let (before, at) = around(src, e.span.start.line, e.span.start.col);
    let ctx = context(before);
    let msg = match &e.code {
        Error::InvalidIdentifier(found) | Error::SuggestRawIdentifier(found) => match ctx {
            Context::Open("Buffer") => {
                let n = if found.bytes().all(|b| b.is_ascii_digit()) { found.as_str() } else { "2" };
                format!("a buffer's capacity is written `Buffer(capacity: {n})`")
            }
            Context::MapKey => {
                format!("a processing time is a distribution such as `Fixed({found})`, not a bare number")
            }
            _ => format!("expected a name or a value here, found `{found}`"),
        },
        Error::ExpectedComma if at == Some('.') => match ctx {
            Context::Field(f) => format!("`{f}` is a whole number: write `{}` without a decimal point", {
                let digits = before.trim_end_matches(|c: char| c.is_ascii_digit());
                &before[digits.len()..]
            }),
            _ => "expected a whole number here, without a decimal point".to_owned(),
        },
        Error::ExpectedComma => "expected a comma between two fields or items".to_owned(),
        Error::IntegerOutOfBounds => {
            // `ron` points at the digits, past a minus sign.
            let negative = at == Some('-') || before.ends_with('-');
            match ctx {
                Context::Field(f) if negative => format!("`{f}` is a whole number and must not be negative"),
                Context::Field(f) => format!("`{f}` is out of range: at most {}", int_max(f)),
                _ => "a whole number here is out of range".to_owned(),
            }
        }
        Error::ExpectedInteger => match ctx {
            Context::Field(f) => format!("`{f}` is a whole number, such as `3`"),
            _ => "expected a whole number".to_owned(),
        },
        Error::ExpectedFloat => match ctx {
            Context::Field(f) => format!("`{f}` is a number, such as `2.5`"),
            Context::MapKey => "expected a number, such as `2.5`".to_owned(),
            _ => "expected a number".to_owned(),
        },
        Error::ExpectedString => "expected a name in double quotes, such as \"M1\"".to_owned(),
        Error::ExpectedStringEnd => "a string is not closed: expected a closing `\"`".to_owned(),
        Error::ExpectedIdentifier => match ctx {
            Context::Field("kind") => {
                "a station kind is written without quotes: `Source`, `Machine`, `Buffer(capacity: N)` or `Sink`"
                    .to_owned()
            }
            _ => "expected a field name or a variant such as `Fixed`, without quotes".to_owned(),
        },
        Error::NoSuchEnumVariant { expected, found, outer } => {
            let outer = outer.as_deref().unwrap_or("");
            let forms = FORMS.iter().find(|(r, _)| *r == outer).map_or_else(|| list(expected), |(_, f)| (*f).to_owned());
            let near = expected.iter().find(|x| x.eq_ignore_ascii_case(found));
            let hint = near.map(|n| format!(" (did you mean `{n}`?)")).unwrap_or_default();
            format!("unknown {} `{found}`{hint}; expected {forms}", word(words, outer))
        }
        Error::NoSuchStructField { expected, found, outer } => {
            let outer = outer.as_deref().unwrap_or("");
            let hint = super::validate::did_you_mean(found, expected.iter().copied())
                .map(|n| format!(" (did you mean `{n}`?)"))
                .unwrap_or_default();
            format!("unknown field `{found}` in {}{hint}; expected one of {}", word(words, outer), list(expected))
        }
        Error::MissingStructField { field, outer } => {
            format!("{} needs the field `{field}`", word(words, outer.as_deref().unwrap_or("")))
        }
        Error::DuplicateStructField { field, outer } => {
            format!("the field `{field}` is given twice in {}", word(words, outer.as_deref().unwrap_or("")))
        }
        Error::ExpectedDifferentStructName { expected, found } => match (*expected, found.as_str()) {
            ("Scenario", "Train") => {
                "this is a training config (`Train(...)`), not a scenario (`Scenario(...)`)".to_owned()
            }
            ("Train", "Scenario") => {
                "this is a scenario (`Scenario(...)`), not a training config (`Train(...)`)".to_owned()
            }
            (x @ ("Scenario" | "Train"), f) => format!("the file must start with `{x}(`, not `{f}(`"),
            (x, f) => format!("expected {} here, written `(...)`, found `{f}(`", word(words, x)),
        },
        Error::ExpectedNamedStructLike(name @ ("Scenario" | "Train")) => {
            format!("the file must start with `{name}(`")
        }
        Error::ExpectedNamedStructLike(name) => format!("expected {} here, written `(...)`", word(words, name)),
        Error::ExpectedDifferentLength { expected, found } => match ctx {
            Context::Field("pos") => format!("a position is written `(x, y)` in millimetres, found {found} number(s)"),
            _ => format!("expected {expected}, found {found} element(s)"),
        },
        Error::Eof => "the file ends early: a bracket or parenthesis is not closed".to_owned(),
        Error::TrailingCharacters => "unexpected text after the closing parenthesis".to_owned(),
        other => {
            let s = other.to_string();
            let mut c = s.chars();
            c.next().map(|f| f.to_lowercase().chain(c).collect()).unwrap_or_default()
        }
    };
    // Whatever names a Rust type still, say it as the schema does.
    let mut msg = msg;
    for (rust, w) in words.iter().chain(SCENARIO_WORDS) {
        msg = msg.replace(&format!("`{rust}`"), w);
        if !matches!(*rust, "Scenario" | "Train") {
            msg = msg.replace(rust, w);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn context_finds_the_field_the_key_or_the_open_variant() {
        assert_eq!(context("        (name: \"A\", quantity: 5"), Context::Field("quantity"));
        assert_eq!(context("kind: Buffer("), Context::Open("Buffer"));
        assert_eq!(context("process: {\"A\": "), Context::MapKey);
        assert_eq!(context("    ["), Context::None);
    }
}
