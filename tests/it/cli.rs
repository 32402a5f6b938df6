//! The `rmc` binary as a user meets it: exit codes, errors on stderr, help on every verb.

use std::process::{Command, Output};

use crate::root;

fn rmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn simulate_prints_a_summary() {
    let o = rmc(&["simulate", "scenarios/srmc.ron", "--policy", "greedy", "--seed", "1"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "outcome   target_reached",
        "parts out WP1 20/20  WP2 20/20",
        "machine",
        "busy",
        "blocked",
        "starved",
        "robot",
        "loaded",
        "idle",
    ] {
        assert!(out.contains(needle), "summary lacks {needle:?}:\n{out}");
    }
}

#[test]
fn simulate_episodes_prints_statistics() {
    let o = rmc(&["simulate", "scenarios/flex.ron", "--policy", "random", "--episodes", "5", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 5);
    assert!(v["makespan_s"]["mean"].as_f64().unwrap() > 0.0);
}

#[test]
fn invalid_files_exit_2_with_positions() {
    let o = rmc(&["validate", "tests/data/invalid/unknown-station.ron", "scenarios/srmc.ron"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains(
            "tests/data/invalid/unknown-station.ron:15:62: unknown station \"M22\" (did you mean \"M2\"?)"
        ),
        "{err}"
    );
    assert!(stdout(&o).contains("ok: scenarios/srmc.ron"));
}

/// A fresh directory for one test, under the system's temporary directory.
fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rmc-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn entries(d: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Usage errors exit 2 with an `error:` line first; our own errors are that one line only.
fn assert_misuse(args: &[&str], says: &str) {
    let o = rmc(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "rmc {args:?}: {err}");
    assert!(err.starts_with("error: "), "rmc {args:?}: {err}");
    assert!(err.contains(says), "rmc {args:?}: expected {says:?} in {err}");
    let ours = !err.contains("For more information, try") && !err.contains("Usage:");
    if ours {
        assert_eq!(err.trim_end().lines().count(), 1, "rmc {args:?}: more than one line: {err}");
    }
    assert!(stdout(&o).is_empty() || args.first() == Some(&"validate"), "rmc {args:?} printed a result");
}

#[test]
fn misuse_exits_2() {
    let d = scratch("misuse");
    let t = d.join("t.jsonl");
    let t = t.to_str().unwrap();
    std::fs::create_dir(d.join("out")).unwrap();
    let out_dir = d.join("out");
    let out_dir = out_dir.to_str().unwrap();
    let slash = format!("{}/", d.join("new").display());
    let bad_utf8 = d.join("latin1.ron");
    std::fs::write(&bad_utf8, b"Scenario(name: \"caf\xe9\")").unwrap();
    let srmc = "scenarios/srmc.ron";
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["simulate", srmc, "--policy", "best"], "unknown policy \"best\""),
        (vec!["simulate", srmc, "--policy", "best"], "rollout, checkpoint:PATH, plan:FILE"),
        (vec!["simulate", "does-not-exist.ron"], "cannot read does-not-exist.ron"),
        (vec!["validate", "does-not-exist.ron"], "cannot read does-not-exist.ron"),
        (vec!["inspect", "does-not-exist.ron"], "cannot read does-not-exist.ron"),
        (vec!["simulate", "scenarios"], "scenarios is a directory"),
        (vec!["inspect", "scenarios/"], "is a directory"),
        (vec!["validate", bad_utf8.to_str().unwrap()], "not UTF-8"),
        (vec!["validate", "/dev/zero"], "larger than 64 MiB"),
        (vec!["simulate", srmc, "--trace", "no-such-dir/t.jsonl"], "directory no-such-dir does not exist"),
        (vec!["simulate", srmc, "--trace", out_dir], "is a directory, expected a file path"),
        (vec!["simulate", srmc, "--gantt", out_dir], "is a directory, expected a file path"),
        (vec!["simulate", srmc, "--trace", &slash], "is a directory, expected a file path"),
        (vec!["simulate", srmc, "--trace", "/proc/rmc-trace.jsonl"], "cannot write /proc/rmc-trace.jsonl"),
        // The probe's temporary name is not the user's business.
        (
            vec!["simulate", srmc, "--trace", "/proc/rmc-trace.jsonl"],
            "cannot write /proc/rmc-trace.jsonl: No such file or directory (os error 2)\n",
        ),
        (vec!["simulate", srmc, "--trace", srmc], "is the scenario file"),
        (vec!["simulate", srmc, "--gantt", "./scenarios/../scenarios/srmc.ron"], "is the scenario file"),
        (vec!["simulate", srmc, "--trace", t, "--gantt", t], "both name"),
        (vec!["simulate", srmc, "--target", "100000000", "--trace", t], "at most 10000000 can be traced"),
        (vec!["simulate", srmc, "--episodes", "0"], "'0' for '--episodes <EPISODES>': must be at least 1"),
        (vec!["simulate", srmc, "--episodes", "1000001"], "must be at most 1000000"),
        (
            vec!["simulate", srmc, "--seed", "18446744073709551615", "--episodes", "3"],
            "runs past the largest seed 18446744073709551615; use --seed at most 18446744073709551613",
        ),
        (vec!["simulate", srmc, "--episodes", "99999999999"], "--episodes"),
        (vec!["simulate", srmc, "--episodes", "-1"], "-1"),
        (vec!["simulate", srmc, "--target", "0"], "--target"),
        (vec!["simulate", srmc, "--target", "1000000000000001"], "--target"),
        (vec!["simulate", srmc, "--seed", "18446744073709551616"], "--seed"),
        (vec!["simulate", srmc, "--trace"], "--trace"),
        (vec!["simulate"], "required"),
        (vec!["validate"], "required"),
        (vec!["frobnicate"], "frobnicate"),
    ];
    for (args, says) in &cases {
        assert_misuse(args, says);
    }
    // No verb at all: the help, on stderr, as a usage error.
    let o = rmc(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("Usage: rmc <COMMAND>"));
    // Nothing was created, and the scenario is intact.
    assert_eq!(entries(&d), ["latin1.ron", "out"]);
    assert!(std::fs::read_to_string(root().join(srmc)).unwrap().starts_with("// sRMC"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn existing_outputs_are_replaced_whole() {
    let d = scratch("replace");
    let (t, g) = (d.join("t.jsonl"), d.join("g.svg"));
    let junk = "junk\n".repeat(100_000);
    std::fs::write(&t, &junk).unwrap();
    std::fs::write(&g, &junk).unwrap();
    let args =
        ["simulate", "scenarios/srmc.ron", "--trace", t.to_str().unwrap(), "--gantt", g.to_str().unwrap()];
    let o = rmc(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let trace = std::fs::read_to_string(&t).unwrap();
    assert!(trace.starts_with(r#"{"ev":"header","version":1,"scenario":"srmc","seed":1,"tick_ms":1}"#));
    assert!(trace.trim_end().lines().last().unwrap().contains(r#""ev":"episode_end""#));
    assert!(trace.ends_with('\n') && !trace.contains("junk"));
    let sc = crate::scenario("scenarios/srmc.ron");
    crate::physics::check_trace(&sc, &trace).unwrap();
    let svg = std::fs::read_to_string(&g).unwrap();
    assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n") && !svg.contains("junk"));
    assert_eq!(entries(&d), ["g.svg", "t.jsonl"], "temporary files left behind");

    // A run refused before it starts leaves both files as they were.
    let again = rmc(&["simulate", "scenarios/srmc.ron", "--policy", "best", "--trace", t.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&t).unwrap(), trace);
    assert_eq!(entries(&d), ["g.svg", "t.jsonl"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn traces_go_into_pipes_and_devices_in_place() {
    let d = scratch("fifo");
    let fifo = d.join("trace.fifo");
    let made = Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        return; // no mkfifo on this system: nothing to test
    }
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    let o = rmc(&["simulate", "scenarios/srmc.ron", "--trace", fifo.to_str().unwrap()]);
    if o.status.code() != Some(0) {
        // Unblock the reader if rmc never opened the pipe (O_NONBLOCK: no wait for a reader).
        use std::os::unix::fs::OpenOptionsExt;
        let _ = std::fs::OpenOptions::new().write(true).custom_flags(0o4000).open(&fifo);
    }
    let trace = reader.join().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(trace.starts_with(r#"{"ev":"header""#) && trace.contains("episode_end"));
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo(), "the pipe was replaced by a file");
    assert_eq!(entries(&d), ["trace.fifo"]);

    // /dev/stdout: the trace has stdout to itself, every line JSON; the summary goes to stderr.
    for args in [vec![], vec!["--json"], vec!["--episodes", "3"]] {
        let mut all = vec!["simulate", "scenarios/srmc.ron", "--trace", "/dev/stdout"];
        all.extend(args);
        let o = rmc(&all);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let out = stdout(&o);
        assert!(out.starts_with(r#"{"ev":"header""#), "{out}");
        for line in out.lines() {
            serde_json::from_str::<serde_json::Value>(line)
                .unwrap_or_else(|e| panic!("rmc {all:?}: not a JSON line ({e}): {line}"));
        }
        assert!(out.trim_end().lines().last().unwrap().contains(r#""ev":"episode_end""#), "{out}");
        assert!(stderr(&o).contains("srmc"), "rmc {all:?}: no summary on stderr");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_verb_has_help() {
    for verb in ["validate", "inspect", "simulate", "train", "eval", "optimal", "replay", "compare"] {
        let o = rmc(&[verb, "--help"]);
        assert_eq!(o.status.code(), Some(0));
        assert!(stdout(&o).contains(&format!("Usage: rmc {verb}")), "{verb} --help");
    }
    // The top-level help points to the documents a new user needs, and each of them exists.
    let o = rmc(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let help = stdout(&o);
    for doc in ["scenarios/README.md", "scenarios/train/README.md", "docs/plans.md"] {
        assert!(help.contains(doc), "rmc --help does not name {doc}: {help}");
        assert!(root().join(doc).is_file(), "rmc --help names {doc}, which does not exist");
    }
    assert!(help.contains("Exit codes: 0 success, 1 runtime failure, 2 invalid input or usage"), "{help}");
}

#[test]
fn inspect_lists_the_resolved_scenario() {
    let o = rmc(&["inspect", "scenarios/srmc.ron", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["stations"].as_array().unwrap().len(), 6);
    assert_eq!(v["stations"][2]["process"]["WP1"], "Fixed(12000)");
    let o = rmc(&["inspect", "scenarios/srmc.ron", "--obs"]);
    assert!(stdout(&o).contains("station.M1.WP1.in_process"));
}

#[test]
fn trace_and_gantt_are_written() {
    let dir = std::env::temp_dir().join(format!("rmc-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (t, g) = (dir.join("t.jsonl"), dir.join("g.svg"));
    let o = rmc(&[
        "simulate",
        "scenarios/grmc.ron",
        "--trace",
        t.to_str().unwrap(),
        "--gantt",
        g.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let trace = std::fs::read_to_string(&t).unwrap();
    assert!(trace.starts_with(r#"{"ev":"header","version":1,"scenario":"grmc","seed":1,"tick_ms":1}"#));
    let svg = std::fs::read_to_string(&g).unwrap();
    assert!(svg.starts_with("<svg") && !svg.contains("MB1") && svg.contains("cobra"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_run_leaves_the_old_trace_or_the_complete_new_one() {
    let d = scratch("kill");
    // The gRMC without its limits, a target large enough that writing the trace takes a while.
    let src = std::fs::read_to_string(root().join("scenarios/grmc.ron")).unwrap();
    let src = src
        .replace("limits: (time: 14400.0, decisions: 200000)", "limits: (time: 1e9, decisions: 100000000)");
    assert!(src.contains("time: 1e9"), "grmc.ron's limits changed");
    let sc = d.join("big.ron");
    std::fs::write(&sc, src).unwrap();
    let (t, reference) = (d.join("t.jsonl"), d.join("reference.jsonl"));
    let args = |out: &std::path::Path| {
        vec![
            "simulate".to_owned(),
            sc.display().to_string(),
            "--target".into(),
            "1500".into(),
            "--trace".into(),
            out.display().to_string(),
        ]
    };

    let start = std::time::Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_rmc")).args(args(&reference)).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let full = start.elapsed();
    let new = std::fs::read(&reference).unwrap();

    let old = b"the previous good trace\n".to_vec();
    for k in 1..=6u32 {
        std::fs::write(&t, &old).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_rmc"))
            .args(args(&t))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(full * k / 6);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let got = std::fs::read(&t).unwrap();
        assert!(
            got == old || got == new,
            "kill {k}/6: a {}-byte trace that is neither the old nor the new",
            got.len()
        );
        // A kill can leave the temporary file (never the trace) half-written; clear it.
        for e in entries(&d).iter().filter(|e| e.starts_with(".t.jsonl.tmp")) {
            std::fs::remove_file(d.join(e)).unwrap();
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// A small XML well-formedness check: allowed characters only, tags nested and closed,
/// attribute values quoted, every `&` an entity or character reference.
fn check_xml(doc: &str) -> Result<(), String> {
    let allowed = |c: char| matches!(c, '\t' | '\n' | '\r' | '\u{20}'..='\u{D7FF}' | '\u{E000}'..='\u{FFFD}' | '\u{10000}'..);
    if let Some(c) = doc.chars().find(|&c| !allowed(c)) {
        return Err(format!("character U+{:04X} is not allowed in XML", c as u32));
    }
    let entity = |rest: &str| {
        let end = rest.find(';').unwrap_or(rest.len());
        let name = &rest[1..end.max(1)];
        end < rest.len()
            && (["amp", "lt", "gt", "quot", "apos"].contains(&name)
                || name
                    .strip_prefix('#')
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())))
    };
    let mut stack: Vec<&str> = Vec::new();
    let mut i = 0;
    while i < doc.len() {
        let rest = &doc[i..];
        if rest.starts_with('&') {
            if !entity(rest) {
                return Err(format!("bare & at byte {i}"));
            }
            i += 1;
        } else if let Some(tag) = rest.strip_prefix('<') {
            let end = tag.find('>').ok_or(format!("unclosed tag at byte {i}"))?;
            let body = &tag[..end];
            if let Some(name) = body.strip_prefix('/') {
                if stack.pop() != Some(name.trim()) {
                    return Err(format!("</{name}> closes nothing open at byte {i}"));
                }
            } else {
                let self_closing = body.ends_with('/');
                let body = body.trim_end_matches('/');
                let name = body.split_whitespace().next().ok_or(format!("empty tag at byte {i}"))?;
                // Attributes: name="value", values without < and with entities only.
                let mut attrs = body[name.len()..].trim();
                while !attrs.is_empty() {
                    let eq =
                        attrs.find("=\"").ok_or(format!("unquoted attribute in <{name}> at byte {i}"))?;
                    let val_end =
                        attrs[eq + 2..].find('"').ok_or(format!("unterminated attribute at byte {i}"))?;
                    let val = &attrs[eq + 2..eq + 2 + val_end];
                    if val.contains('<') || val.match_indices('&').any(|(k, _)| !entity(&val[k..])) {
                        return Err(format!("bad attribute value {val:?} at byte {i}"));
                    }
                    attrs = attrs[eq + 3 + val_end..].trim_start();
                }
                if !self_closing {
                    stack.push(name);
                }
            }
            i += 1 + end + 1;
        } else {
            if rest.starts_with('>') {
                return Err(format!("bare > at byte {i}"));
            }
            i += rest.chars().next().map_or(1, char::len_utf8);
        }
    }
    if stack.is_empty() {
        Ok(())
    } else {
        Err(format!("unclosed elements {stack:?}"))
    }
}

#[test]
fn the_xml_check_catches_what_it_should() {
    assert!(check_xml(r#"<svg a="1"><text>a &amp; &lt;b&gt; &#39;</text><rect/></svg>"#).is_ok());
    for bad in [
        "<svg><text>a & b</text></svg>",
        "<svg><text>a</svg>",
        "<svg a=\"<\"/>",
        "<svg>\u{0}</svg>",
        "<svg a=1/>",
    ] {
        assert!(check_xml(bad).is_err(), "{bad}");
    }
}

#[test]
fn gantt_of_names_with_markup_is_well_formed_xml() {
    let d = scratch("markup");
    let cell = r#"Scenario(
        name: "a<b>&\"c\"",
        stations: [
            (name: "in'1", kind: Source, pos: (0.0, 0.0)),
            (name: "M<1>&amp;", kind: Machine, pos: (300.0, 0.0), process: {"A\"&'<": Fixed(2.0)}),
            (name: "out]]>", kind: Sink, pos: (600.0, 0.0)),
        ],
        robots: [(name: "r\"1\" & <r2>", home: "in'1", speed: 500.0, pick: 0.5, place: 0.5)],
        types: [(name: "A\"&'<", source: "in'1", quantity: 2, route: ["M<1>&amp;"], sink: "out]]>")],
        links: [
            (from: "in'1", to: "M<1>&amp;", types: ["A\"&'<"], robots: ["r\"1\" & <r2>"]),
            (from: "M<1>&amp;", to: "out]]>", types: ["A\"&'<"], robots: ["r\"1\" & <r2>"]),
        ],
    )"#;
    let (file, g) = (d.join("markup.ron"), d.join("g.svg"));
    std::fs::write(&file, cell).unwrap();
    let o = rmc(&["simulate", file.to_str().unwrap(), "--gantt", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let svg = std::fs::read_to_string(&g).unwrap();
    check_xml(&svg).unwrap_or_else(|e| panic!("{e}\n{svg}"));
    for shown in ["M&lt;1&gt;&amp;amp;", "r&quot;1&quot; &amp; &lt;r2&gt;", "A&quot;&amp;&apos;&lt;"] {
        assert!(svg.contains(shown), "{shown} not in\n{svg}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn control_characters_in_names_are_refused_with_their_position() {
    let d = scratch("controls");
    let file = d.join("controls.ron");
    let src = std::fs::read_to_string(root().join("scenarios/srmc.ron"))
        .unwrap()
        .replacen("(name: \"M1\"", "(name: \"M\u{0}1\"", 1)
        .replacen("(name: \"cobra\"", "(name: \"co\u{7}bra\"", 1);
    std::fs::write(&file, &src).unwrap();
    let o = rmc(&["validate", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(!err.contains('\u{0}') && !err.contains('\u{7}'), "raw control bytes in {err:?}");
    let f = file.to_str().unwrap();
    assert!(
        err.contains(&format!(
            "{f}:16:16: station name \"M\\u{{0}}1\" contains U+0000, a control character; names must be printable text"
        )),
        "{err}"
    );
    assert!(err.contains(&format!("{f}:23:16: robot name \"co\\u{{7}}bra\" contains U+0007")), "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// Runs rmc with its stdout a pipe whose reading end is already closed (`rmc … | head` once
/// `head` has gone): every write to stdout fails with a broken pipe.
fn rmc_into_closed_pipe(args: &[&str]) -> Output {
    // The writing end of a pipe whose only reader, `true`, has exited.
    let mut reader = Command::new("true").stdin(std::process::Stdio::piped()).spawn().unwrap();
    let writer = reader.stdin.take().unwrap();
    assert!(reader.wait().unwrap().success());
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).stdout(writer).output().unwrap()
}

#[test]
fn a_closed_stdout_ends_every_verb_quietly() {
    let d = scratch("pipe");
    let run = d.join("run");
    let run_s = run.to_str().unwrap();
    let train = ["train", "tests/data/train/small.ron", "--episodes", "2", "--no-plots", "--out", run_s];
    let cases: Vec<Vec<&str>> = vec![
        vec!["simulate", "scenarios/flex.ron", "--episodes", "100", "--json"],
        vec!["simulate", "scenarios/srmc.ron"],
        vec!["inspect", "scenarios/grmc.ron", "--obs"],
        vec!["inspect", "scenarios/grmc.ron"],
        vec!["validate", "scenarios/srmc.ron", "scenarios/grmc.ron"],
        train.to_vec(),
        vec!["eval", run_s, "--episodes", "1"],
        vec!["simulate", "--help"],
    ];
    for args in &cases {
        let o = rmc_into_closed_pipe(args);
        assert_eq!(o.status.code(), Some(0), "rmc {args:?}: {}", stderr(&o));
        assert_eq!(stderr(&o), "", "rmc {args:?} wrote to stderr");
    }
    // The run finished before its report hit the closed pipe.
    assert!(run.join("summary.json").is_file());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn episode_statistics_keep_makespan_to_the_episodes_that_reached_the_target() {
    let o = rmc(&["simulate", "scenarios/flex.ron", "--policy", "random", "--episodes", "20", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let eps = v["episodes"].as_array().unwrap();
    let reached: Vec<f64> = eps
        .iter()
        .filter(|e| e["metrics"]["outcome"] == "target_reached")
        .map(|e| e["metrics"]["makespan"].as_f64().unwrap() / 1000.0)
        .collect();
    let deadlocks = eps.iter().filter(|e| e["metrics"]["outcome"] == "deadlock").count();
    // The seeds give both outcomes, so mixing them would show.
    assert!(!reached.is_empty() && deadlocks > 0, "{} reached, {deadlocks} deadlocks", reached.len());
    let mean = reached.iter().sum::<f64>() / reached.len() as f64;
    assert!((v["makespan_s"]["mean"].as_f64().unwrap() - mean).abs() < 1e-9, "{}", v["makespan_s"]);
    assert_eq!(v["makespan_s"]["episodes"], reached.len());
    let max = reached.iter().copied().fold(f64::MIN, f64::max);
    assert_eq!(v["makespan_s"]["max"].as_f64().unwrap(), max);
    assert_eq!(v["outcomes"]["target_reached"], reached.len());
    assert_eq!(v["outcomes"]["deadlock"], deadlocks);
    assert_eq!(v["outcomes"]["time_limit"], 0);
    assert_eq!(v["outcomes"]["decision_limit"], 0);

    let o = rmc(&["simulate", "scenarios/flex.ron", "--policy", "random", "--episodes", "20"]);
    let table = stdout(&o);
    let needle = format!(
        "outcomes  target_reached {}  deadlock {deadlocks}  time_limit 0  decision_limit 0",
        reached.len()
    );
    assert!(table.contains(&needle), "{table}");
    assert!(table.contains(&format!("makespan (s), {} reached  {mean:.3}", reached.len())), "{table}");

    // No episode reached the target: no makespan at all.
    let o = rmc(&["simulate", "scenarios/grmc.ron", "--policy", "fifo", "--episodes", "3", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(v["makespan_s"].is_null(), "{}", v["makespan_s"]);
    assert_eq!(v["outcomes"]["deadlock"], 3);
    let o = rmc(&["simulate", "scenarios/grmc.ron", "--policy", "fifo", "--episodes", "3"]);
    assert!(stdout(&o).contains("makespan (s), 0 reached  -"), "{}", stdout(&o));
}
