//! Malformed scenario files: the shipped files mutated (byte flips, truncation, deleted,
//! duplicated and swapped lines, extreme numbers, junk tokens, deep nesting) must each end in
//! `Ok` or in errors that name the file and a position, never in a panic, an overflow or a
//! hang. A mutant that validates is also simulated briefly with its invariants checked. The
//! inputs the fuzzer found are kept in `tests/data/fuzz/` and must fail cleanly.

use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use proptest::prelude::*;
use rmc_engine::policy::{run, Baseline};
use rmc_engine::scenario::Limits;
use rmc_engine::{Scenario, Sim, SimConfig};

use crate::cellgen::config;
use crate::physics::check_trace;
use crate::random_cells::{checked_episode, Checked};
use crate::{rel, root};

/// The fuzz crate's shared checks, compiled here so that they keep up with the engine. (It
/// brings its own copy of the trace checker, whose report this binary reads elsewhere.)
#[path = "../../fuzz/src/lib.rs"]
#[allow(dead_code, clippy::duplicate_mod)]
mod fuzz_lib;

const NAME: &str = "mutant.ron";

/// Numbers at and past every edge the loader has.
const EXTREMES: &[&str] = &[
    "1e308",
    "-1e308",
    "-0.0",
    "NaN",
    "inf",
    "-inf",
    "0",
    "-1",
    "1e-308",
    "0.0004999",
    "0.0005",
    "999999999.9996",
    "1000000000.0005",
    "1e9",
    "1e15",
    "1e16",
    "4294967295",
    "4294967296",
    "9007199254740993",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999999999",
];

/// Fragments that break structure in more interesting ways than random bytes.
const JUNK: &[&str] = &[
    ",",
    ":",
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    "\"",
    "//",
    "/*",
    "*/",
    "Some(",
    "None",
    "r#\"",
    "'",
    "\\",
    "é",
    "\u{0}",
    "Buffer(capacity: 0)",
    "interval: 0.0,",
    "quantity: 0,",
    "name: \"\",",
    "#![enable(unwrap_newtypes)]",
];

#[derive(Clone, Debug)]
enum Mutation {
    FlipByte(usize, u8),
    Truncate(usize),
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    Number(usize, usize),
    Insert(usize, usize),
    DeleteSpan(usize, u8),
    Deep(usize, u16),
    DeleteField(usize),
    DuplicateField(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::FlipByte(i, b)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        3 => (any::<usize>(), 0..EXTREMES.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
        1 => (any::<usize>(), 0..JUNK.len()).prop_map(|(i, k)| Mutation::Insert(i, k)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, n)| Mutation::DeleteSpan(i, n)),
        1 => (any::<usize>(), 1u16..2000).prop_map(|(i, d)| Mutation::Deep(i, d)),
        2 => any::<usize>().prop_map(Mutation::DeleteField),
        2 => any::<usize>().prop_map(Mutation::DuplicateField),
    ]
}

/// The largest char boundary at or below `i`.
fn boundary(s: &str, i: usize) -> usize {
    let mut i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Byte ranges of the numbers in `s` (a digit run, with sign, point and exponent).
fn numbers(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_' || b[i - 1] == b'#');
        if starts && !word {
            let start = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_alphanumeric() || b[i] == b'.' || b[i] == b'-' && b[i - 1] == b'e')
            {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Byte ranges of the `name: value` fields in `s`, each with its trailing comma if any.
fn fields(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            (b[i].is_ascii_lowercase() || b[i] == b'_') && (i == 0 || !b[i - 1].is_ascii_alphanumeric());
        if !starts {
            i += 1;
            continue;
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
            i += 1;
        }
        if b.get(i) != Some(&b':') {
            continue;
        }
        // The value: up to a comma or a closing bracket at depth 0, skipping strings.
        let (mut depth, mut j, mut in_str) = (0i32, i + 1, false);
        while j < b.len() {
            match b[j] {
                b'\\' if in_str => j += 1,
                b'"' => in_str = !in_str,
                b'(' | b'[' | b'{' if !in_str => depth += 1,
                b')' | b']' | b'}' if !in_str => {
                    if depth == 0 {
                        break;
                    }
                    depth -= 1;
                }
                b',' if !in_str && depth == 0 => {
                    j += 1;
                    break;
                }
                _ => {}
            }
            j += 1;
        }
        out.push((start, boundary(s, j.min(b.len()))));
    }
    out
}

fn apply(src: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = src.split_inclusive('\n').collect();
    let nl = lines.len().max(1);
    match *m {
        Mutation::FlipByte(i, v) => {
            let mut bytes = src.as_bytes().to_vec();
            if !bytes.is_empty() {
                let i = i % bytes.len();
                bytes[i] = v;
            }
            String::from_utf8_lossy(&bytes).into_owned()
        }
        Mutation::Truncate(i) => src[..boundary(src, i % (src.len() + 1))].to_owned(),
        Mutation::DeleteLine(i) => {
            let mut l = lines.clone();
            if !l.is_empty() {
                l.remove(i % nl);
            }
            l.concat()
        }
        Mutation::DuplicateLine(i) => {
            let mut l = lines.clone();
            if !l.is_empty() {
                l.insert(i % nl, lines[i % nl]);
            }
            l.concat()
        }
        Mutation::SwapLines(a, b) => {
            let mut l = lines.clone();
            if !l.is_empty() {
                l.swap(a % nl, b % nl);
            }
            l.concat()
        }
        Mutation::Number(i, k) => {
            let nums = numbers(src);
            if nums.is_empty() {
                return src.to_owned();
            }
            let (a, b) = nums[i % nums.len()];
            format!("{}{}{}", &src[..a], EXTREMES[k], &src[b..])
        }
        Mutation::Insert(i, k) => {
            let at = boundary(src, i % (src.len() + 1));
            format!("{}{}{}", &src[..at], JUNK[k], &src[at..])
        }
        Mutation::DeleteSpan(i, n) => {
            let a = boundary(src, i % (src.len() + 1));
            let b = boundary(src, a + n as usize);
            format!("{}{}", &src[..a], &src[b..])
        }
        Mutation::DeleteField(i) | Mutation::DuplicateField(i) => {
            let fs = fields(src);
            if fs.is_empty() {
                return src.to_owned();
            }
            let (a, b) = fs[i % fs.len()];
            if matches!(m, Mutation::DeleteField(_)) {
                format!("{}{}", &src[..a], &src[b..])
            } else {
                format!("{} {}{}", &src[..b], &src[a..b], &src[b..])
            }
        }
        Mutation::Deep(i, depth) => {
            let at = boundary(src, i % (src.len() + 1));
            let d = depth as usize;
            format!("{}{}{}{}", &src[..at], "[".repeat(d), "]".repeat(d), &src[at..])
        }
    }
}

/// Every file the mutations start from.
fn seeds() -> Vec<(String, String)> {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in ["scenarios", "tests/data/invalid", "tests/data/regressions"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "ron") {
                files.push(p);
            }
        }
    }
    files.sort();
    files.into_iter().map(|p| (rel(&p), std::fs::read_to_string(&p).unwrap())).collect()
}

/// What must hold for any text: a clean `Err` with positions, or an `Ok` that simulates.
fn check_text(src: &str) -> Result<(), String> {
    let lines = src.lines().count().max(1);
    match Scenario::from_ron(src, NAME) {
        Err(errs) => {
            if errs.0.is_empty() {
                return Err("an error result with no error".into());
            }
            for e in &errs.0 {
                let msg = e.to_string();
                let Some(p) = e.pos else { return Err(format!("no position: {msg}")) };
                if e.file != NAME || p.line == 0 || p.col == 0 || p.line > lines + 1 {
                    return Err(format!("bad position {p:?} in a {lines}-line file: {msg}"));
                }
                if !msg.starts_with(&format!("{NAME}:{}:{}: ", p.line, p.col)) || msg.contains('\n') {
                    return Err(format!("not one line naming file:line:col: {msg:?}"));
                }
                if let Some(c) = msg.chars().find(|&c| rmc_engine::scenario::text::is_unprintable(c)) {
                    return Err(format!("raw U+{:04X} in the message: {msg:?}", c as u32));
                }
                // The schema's words, never a Rust type name or `ron`'s advice on identifiers.
                let leak = rmc_engine::scenario::syntax::SCENARIO_WORDS
                    .iter()
                    .map(|(rust, _)| *rust)
                    .filter(|r| r.ends_with("Spec") || *r == "OrderedMap")
                    .chain(["raw identifier", "std identifier"])
                    .find(|r| msg.contains(r));
                if let Some(r) = leak {
                    return Err(format!("the message names {r:?}: {msg:?}"));
                }
                let kind = e.kind.to_string();
                if kind.chars().next().is_some_and(char::is_uppercase) || kind.ends_with('.') {
                    return Err(format!("not lowercase without a trailing period: {kind:?}"));
                }
            }
            Ok(())
        }
        Ok(sc) => {
            // Briefly: a mutant may ask for a trillion parts or a day of 1 ms releases.
            let limits = sc.limits();
            let brief = Limits { decisions: limits.decisions.min(300), time: limits.time.min(3_600_000) };
            let sc = sc.with_limits(brief).map_err(|e| e.to_string())?;
            let small = sc.types().iter().all(|t| t.quantity <= 1000);
            let sc = Arc::new(sc);
            let (jsonl, _) = checked_episode(&sc, 1, 2, small).map_err(|e| e.to_string())?;
            if small {
                check_trace(&sc, &jsonl).map_err(|e| format!("{e:#}"))?;
            }
            for policy in Baseline::ALL {
                let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
                run(&mut sim, 1, &mut Checked(policy.controller())).map_err(|e| e.to_string())?;
                sim.check_invariants()?;
            }
            Ok(())
        }
    }
}

/// `check_text` on its own thread, so that a hang fails the test instead of stalling it.
fn check_text_in_time(src: String) -> Result<(), String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(check_text(&src));
    });
    match rx.recv_timeout(Duration::from_secs(30)) {
        Ok(r) => r,
        Err(mpsc::RecvTimeoutError::Timeout) => Err("no answer within 30 s (a hang)".into()),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err("panicked".into()),
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn mutated_files_fail_cleanly_or_run(file in any::<usize>(), muts in prop::collection::vec(mutation(), 1..=3)) {
        let seeds = seeds();
        let (name, src) = &seeds[file % seeds.len()];
        let mut text = src.clone();
        for m in &muts {
            text = apply(&text, m);
        }
        if let Err(e) = check_text_in_time(text.clone()) {
            return Err(TestCaseError::fail(format!("{name} {muts:?}: {e}\n{text}")));
        }
    }
}

#[test]
fn every_single_extreme_number_fails_cleanly_or_runs() {
    // Exhaustive where it is cheap: each number of srmc.ron replaced by each extreme.
    let src = std::fs::read_to_string(root().join("scenarios/srmc.ron")).unwrap();
    for i in 0..numbers(&src).len() {
        for (k, extreme) in EXTREMES.iter().enumerate() {
            let text = apply(&src, &Mutation::Number(i, k));
            check_text_in_time(text).unwrap_or_else(|e| panic!("number {i} -> {extreme}: {e}"));
        }
    }
}

#[test]
fn fuzzer_findings_fail_cleanly() {
    let dir = root().join("tests/data/fuzz");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    files.sort();
    // The folder keeps the inputs named in its README; a walk over nothing tests nothing.
    assert!(files.len() >= 5, "only {} inputs in {}", files.len(), rel(&dir));
    for file in &files {
        let src = String::from_utf8_lossy(&std::fs::read(file).unwrap()).into_owned();
        check_text_in_time(src).unwrap_or_else(|e| panic!("{}: {e}", rel(file)));
    }
}

#[test]
fn fuzz_helpers_accept_the_training_configs() {
    for dir in ["scenarios/train", "tests/data/train"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "ron") {
                let src = std::fs::read_to_string(&p).unwrap();
                assert!(fuzz_lib::check_train_config(&src).is_some(), "{}", p.display());
            }
        }
    }
    for e in std::fs::read_dir(root().join("tests/data/invalid-train")).unwrap() {
        let src = std::fs::read_to_string(e.unwrap().path()).unwrap();
        assert!(fuzz_lib::check_train_config(&src).is_none());
    }
}

#[test]
fn fuzz_helpers_accept_the_seed_corpus() {
    for (name, src) in seeds() {
        if let Some(sc) = fuzz_lib::check_scenario(&fuzz_lib::text(src.as_bytes())) {
            for policy in Baseline::ALL {
                fuzz_lib::simulate_capped(&sc, policy, 1, 200, 3600);
            }
        } else {
            assert!(name.starts_with("tests/data/invalid/"), "{name} did not validate");
        }
    }
}

#[test]
fn field_mutations_find_fields() {
    let src = r#"(name: "a, b", pos: (1.0, 2.0), kind: Buffer(capacity: 2))"#;
    let f: Vec<&str> = fields(src).into_iter().map(|(a, b)| &src[a..b]).collect();
    assert_eq!(f, ["name: \"a, b\",", "pos: (1.0, 2.0),", "kind: Buffer(capacity: 2)", "capacity: 2"]);
    assert_eq!(apply(src, &Mutation::DeleteField(1)), r#"(name: "a, b",  kind: Buffer(capacity: 2))"#);
    assert_eq!(
        apply(src, &Mutation::DuplicateField(0)),
        r#"(name: "a, b", name: "a, b", pos: (1.0, 2.0), kind: Buffer(capacity: 2))"#
    );
}
