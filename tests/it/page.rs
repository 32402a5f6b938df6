//! `rmc simulate --html`, `rmc replay` and `rmc compare` as a user runs them: pages written
//! whole and deterministically, names escaped, traces of the wrong cell or with a bad line
//! refused with file:line, the state at an instant. The page itself is tested in a browser
//! (tests/browser).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::root;

fn rmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmc-page-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Simulates `cell` under `policy`, writing its trace and page into `d`.
fn simulate(d: &Path, cell: &str, policy: &str) -> (PathBuf, PathBuf) {
    let (t, h) = (d.join(format!("{policy}.jsonl")), d.join(format!("{policy}.html")));
    let o = rmc(&["simulate", cell, "--policy", policy, "--trace", s(&t), "--html", s(&h)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    (t, h)
}

/// The JSON data embedded in a page.
fn page_data(html: &str) -> serde_json::Value {
    let start = html.find(r#"<script type="application/json" id="rmc-data">"#).unwrap();
    let rest = &html[start..];
    let body = &rest[rest.find('>').unwrap() + 1..rest.find("</script>").unwrap()];
    serde_json::from_str(body).unwrap()
}

#[test]
fn a_page_is_deterministic_and_holds_the_cell_and_the_trace() {
    let d = dir("det");
    let (t, h) = simulate(&d, "scenarios/grmc.ron", "greedy");
    let first = fs::read(&h).unwrap();
    simulate(&d, "scenarios/grmc.ron", "greedy");
    assert_eq!(fs::read(&h).unwrap(), first, "same run, same bytes");
    let v = page_data(&String::from_utf8(first).unwrap());
    assert_eq!(v["cell"]["stations"].as_array().unwrap().len(), 9);
    assert_eq!(v["cell"]["robots"].as_array().unwrap().len(), 2);
    let lines = fs::read_to_string(&t).unwrap().lines().count();
    assert_eq!(
        v["runs"][0]["events"].as_array().unwrap().len(),
        (lines - 1) * v["stride"].as_u64().unwrap() as usize
    );
    assert_eq!(v["runs"][0]["reason"], "target_reached");
    // No network: no URL other than the SVG namespace, and a policy that forbids fetching.
    let html = fs::read_to_string(&h).unwrap();
    assert!(html.contains("default-src 'none'"));
    let urls: Vec<&str> =
        html.match_indices("http").map(|(i, _)| &html[i..(i + 30).min(html.len())]).collect();
    assert!(
        urls.iter().all(|u| u.starts_with("http://www.w3.org/2000/svg") || u.starts_with("http-equiv")),
        "{urls:?}"
    );
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_name_that_closes_the_script_is_escaped() {
    let d = dir("evil");
    let evil = "</script><script>alert(1)</script>";
    let src = fs::read_to_string(root().join("scenarios/srmc.ron"))
        .unwrap()
        .replace("\"M1\"", &format!("{evil:?}"));
    let ron = d.join("evil.ron");
    fs::write(&ron, src).unwrap();
    let (_, h) = simulate(&d, s(&ron), "greedy");
    let html = fs::read_to_string(&h).unwrap();
    assert!(!html.contains(evil));
    assert_eq!(html.matches("</script>").count(), 2, "only the page's own two script elements close");
    let v = page_data(&html);
    assert_eq!(v["cell"]["stations"][2]["name"], evil);
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn replay_writes_the_same_cell_and_events_as_simulate() {
    let d = dir("replay");
    let (t, h) = simulate(&d, "scenarios/srmc.ron", "fifo");
    let r = d.join("replayed.html");
    let o = rmc(&["replay", s(&t), "--scenario", "scenarios/srmc.ron", "--html", s(&r)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (a, b) = (page_data(&fs::read_to_string(&h).unwrap()), page_data(&fs::read_to_string(&r).unwrap()));
    assert_eq!(a["cell"], b["cell"]);
    assert_eq!(a["runs"][0]["events"], b["runs"][0]["events"]);
    assert_eq!(a["runs"][0]["deadlock"], b["runs"][0]["deadlock"]);
    assert_eq!(b["runs"][0]["reason"], "deadlock");
    assert_eq!(b["runs"][0]["label"], "fifo.jsonl");
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn replay_prints_the_state_at_an_instant() {
    let d = dir("state");
    let (t, _) = simulate(&d, "scenarios/srmc.ron", "greedy");
    let o = rmc(&["replay", s(&t), "--scenario", "scenarios/srmc.ron", "--state-at", "902817", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The makespan of this run (srmc, greedy, seed 1; `rmc simulate` prints 902.817 s): every
    // part is out, every machine empty.
    assert_eq!(
        v["parts_out"],
        serde_json::json!([{"type": "WP1", "out": 20, "target": 20}, {"type": "WP2", "out": 20, "target": 20}])
    );
    assert!(v["machines"].as_array().unwrap().iter().all(|m| m["phase"] == "starved"), "{v}");
    let o = rmc(&["replay", s(&t), "--scenario", "scenarios/srmc.ron", "--state-at", "0"]);
    let text = String::from_utf8(o.stdout).unwrap();
    // At 0 the cobra is already picking: it starts at its home IB1, so its empty leg takes 0 ticks.
    assert!(text.starts_with("t 0\nmachine M1 starved -\n"), "{text}");
    assert!(text.contains("robot cobra picking at IB1 to IB1 carrying WP1#0\n"), "{text}");
    assert!(text.contains("out WP2 0/20\n"), "{text}");
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_trace_of_another_cell_or_with_a_bad_line_is_refused_and_no_page_is_written() {
    let d = dir("bad");
    let (t, _) = simulate(&d, "scenarios/grmc.ron", "greedy");
    let out = d.join("out.html");
    let o = rmc(&["replay", s(&t), "--scenario", "scenarios/srmc.ron", "--html", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let want = format!("error: {}:1: the trace is of scenario \"grmc\", not of \"srmc\"", t.display());
    assert!(stderr(&o).starts_with(&want), "{}", stderr(&o));
    assert!(!out.exists());

    let text = fs::read_to_string(&t).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[3] = r#"{"t":0,"ev":"pick","robot":"cobra","wp":"WP1#0","station":"M7"}"#;
    let broken = d.join("broken.jsonl");
    fs::write(&broken, lines.join("\n")).unwrap();
    let o = rmc(&["replay", s(&broken), "--scenario", "scenarios/grmc.ron", "--html", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let want = format!("error: {}:4: no station \"M7\" in scenario grmc\n", broken.display());
    assert_eq!(stderr(&o), want);
    lines[3] = "{\"t\":0,";
    fs::write(&broken, lines.join("\n")).unwrap();
    let o = rmc(&["replay", s(&broken), "--scenario", "scenarios/grmc.ron", "--html", s(&out)]);
    assert!(
        stderr(&o).starts_with(&format!("error: {}:4:7: not JSON: ", broken.display())),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    let o = rmc(&["replay", s(&t), "--scenario", "scenarios/grmc.ron", "--html", s(&t)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("refusing to overwrite an input"), "{}", stderr(&o));
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn compare_puts_two_runs_on_one_page() {
    let d = dir("compare");
    let (a, _) = simulate(&d, "scenarios/srmc-shared.ron", "fifo");
    let (b, _) = simulate(&d, "scenarios/srmc-shared.ron", "greedy");
    let out = d.join("ab.html");
    let o = rmc(&["compare", s(&a), s(&b), "--scenario", "scenarios/srmc-shared.ron", "--html", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = page_data(&fs::read_to_string(&out).unwrap());
    let reasons: Vec<&str> =
        v["runs"].as_array().unwrap().iter().map(|r| r["reason"].as_str().unwrap()).collect();
    assert_eq!(reasons, ["deadlock", "target_reached"]);
    let o = rmc(&["compare", s(&a), s(&b), "--scenario", "scenarios/srmc.ron", "--html", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("the trace is of scenario \"srmc-shared\", not of \"srmc\""),
        "{}",
        stderr(&o)
    );
    fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_page_verbs_have_help() {
    for (verb, flag) in [("replay", "--state-at"), ("compare", "--scenario"), ("simulate", "--html")] {
        let o = rmc(&[verb, "--help"]);
        assert_eq!(o.status.code(), Some(0));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains("Usage: rmc") && out.contains(flag), "{verb} --help:\n{out}");
    }
}
