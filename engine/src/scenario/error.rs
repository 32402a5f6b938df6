//! Scenario errors: what is wrong, in which file, at which line and column.

use std::fmt;

use super::span::Pos;
use super::text::escaped;

/// One problem found in a scenario file.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    pub file: String,
    pub pos: Option<Pos>,
    pub kind: ErrorKind,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.pos {
            Some(p) => {
                write!(f, "{}:{}:{}: {}", escaped(&self.file), p.line, p.col, escaped(&self.kind.to_string()))
            }
            None => write!(f, "{}: {}", escaped(&self.file), escaped(&self.kind.to_string())),
        }
    }
}

impl std::error::Error for ScenarioError {}

fn suggest(s: &Option<String>) -> String {
    match s {
        Some(s) => format!(" (did you mean \"{s}\"?)"),
        None => String::new(),
    }
}

/// A number as a person reads it: plain, or in exponent form when plain would be very long
/// (`1e-300`, not three hundred zeros).
fn num(v: &f64) -> String {
    let v = *v;
    if v.is_finite() && v != 0.0 && !(1e-3..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// What is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ErrorKind {
    #[error("syntax error: {0}")]
    Syntax(String),
    #[error("unknown {what} \"{name}\"{}", suggest(.suggestion))]
    UnknownName { what: &'static str, name: String, suggestion: Option<String> },
    #[error("{what} \"{name}\" contains U+{code:04X}, {}; names must be printable text", super::text::kind_of(char::from_u32(*.code).unwrap_or('\0')))]
    Unprintable { what: String, name: String, code: u32 },
    #[error("duplicate {what} name \"{name}\"")]
    DuplicateName { what: &'static str, name: String },
    #[error("{what} must not be empty")]
    Empty { what: String },
    #[error("{context}: \"{name}\" is a {found}, expected a {expected}")]
    WrongKind { context: String, name: String, expected: &'static str, found: &'static str },
    #[error("buffer \"{station}\" has capacity 0; a buffer must hold at least one workpiece")]
    ZeroCapacity { station: String },
    #[error("{what} is {}: {reason}", num(.value))]
    BadNumber { what: String, value: f64, reason: &'static str },
    #[error("robot \"{robot}\" has speed {}; speed must be a finite number > 0 (mm/s)", num(.value))]
    BadSpeed { robot: String, value: f64 },
    #[error("robot \"{robot}\" has speed {} mm/s: crossing the cell ({} mm) would take longer than the 1e9 s a scenario may give", num(.value), num(&.span.round()))]
    SlowRobot { robot: String, value: f64, span: f64 },
    #[error("type \"{ty}\" has quantity {value}; a source may hold at most {max} workpieces of a type")]
    HugeQuantity { ty: String, value: u64, max: u64 },
    #[error("type \"{ty}\" has an empty route; give at least one process step")]
    NoRoute { ty: String },
    #[error("type \"{ty}\" has quantity 0; its source must hold at least one workpiece")]
    NoQuantity { ty: String },
    #[error("machine \"{machine}\" has no processing time for type \"{ty}\", which its route sends there")]
    NoProcessTime { machine: String, ty: String },
    #[error("station \"{station}\" is a {kind} and cannot have processing times; only machines process")]
    ProcessOnNonMachine { station: String, kind: &'static str },
    #[error("duplicate {what} \"{key}\"")]
    DuplicateKey { what: String, key: String },
    #[error("link {from} -> {to} is served by no robot")]
    UnservedLink { from: String, to: String },
    #[error("link {from} -> {to} allows no workpiece type")]
    NoTypesOnLink { from: String, to: String },
    #[error("link {from} -> {to}: {reason}")]
    BadLink { from: String, to: String, reason: String },
    #[error("link {from} -> {to} for type \"{ty}\" and robot \"{robot}\" is given twice")]
    DuplicateLink { from: String, to: String, ty: String, robot: String },
    #[error("link {from} -> {to} lists {what} \"{name}\" twice")]
    DuplicateOnLink { from: String, to: String, what: &'static str, name: String },
    #[error("link {from} -> {to} gives a duration for robot \"{robot}\", which does not serve it")]
    DurationForNonServingRobot { from: String, to: String, robot: String },
    #[error("type \"{ty}\", route step {step}: no path of links allowed for \"{ty}\" leads from \"{from}\" to {to}")]
    NoPath { ty: String, step: usize, from: String, to: String },
    #[error("type \"{ty}\": no path of links allowed for \"{ty}\" leads from \"{from}\" (its last step) to its sink \"{sink}\"")]
    UnreachableSink { ty: String, from: String, sink: String },
}

/// Every problem found in one file; `Display` prints one per line, each as
/// `file:line:col: what` (a program adds its own `error: ` prefix).
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioErrors(pub Vec<ScenarioError>);

impl fmt::Display for ScenarioErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ScenarioErrors {}
