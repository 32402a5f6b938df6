//! `rmc replay` (a saved trace: its page, or the state at an instant) and `rmc compare` (two
//! traces of one cell in lock-step on one page).

use std::fmt::Write as _;
use std::io::Read as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use rmc_engine::Scenario;

use super::trace_in::{self, LoadedTrace};
use super::{html, state, Run};
use crate::output::{check_writable, load_scenario, same_file, write_atomic};
use crate::InvalidInput;

/// The largest trace read: a 10^7-workpiece run's trace is about this size.
const MAX_TRACE_BYTES: u64 = 4 << 30;

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A trace written by `rmc simulate --trace` (JSON Lines).
    pub trace: PathBuf,
    /// The scenario the trace was recorded on (.ron); the trace's header must name it.
    #[arg(long, value_name = "FILE")]
    pub scenario: PathBuf,
    /// Write the replay page (one self-contained HTML file); an existing file is replaced
    /// atomically.
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
    /// Print the cell's state after every event at or before this instant (ticks).
    #[arg(long, value_name = "T")]
    pub state_at: Option<u64>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// The first trace (JSON Lines).
    pub a: PathBuf,
    /// The second trace, of the same scenario.
    pub b: PathBuf,
    /// The scenario both traces were recorded on (.ron).
    #[arg(long, value_name = "FILE")]
    pub scenario: PathBuf,
    /// Write the side-by-side page; an existing file is replaced atomically.
    #[arg(long, value_name = "FILE")]
    pub html: PathBuf,
}

fn read_trace(path: &Path, sc: &Scenario) -> Result<LoadedTrace> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a trace file", path.display())).into());
    }
    let cannot = |e: std::io::Error| InvalidInput(format!("cannot read {}: {e}", path.display()));
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(cannot)?
        .take(MAX_TRACE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > MAX_TRACE_BYTES {
        return Err(InvalidInput(format!(
            "cannot read {}: larger than {} GiB",
            path.display(),
            MAX_TRACE_BYTES >> 30
        ))
        .into());
    }
    let text = String::from_utf8(bytes)
        .map_err(|_| InvalidInput(format!("cannot read {}: not UTF-8 text", path.display())))?;
    Ok(trace_in::parse(&text, path, sc)?)
}

/// Refuses an output that is one of the inputs, before anything is read.
fn check_output(out: &Path, inputs: &[&Path]) -> Result<()> {
    check_writable(out)?;
    if let Some(i) = inputs.iter().find(|i| same_file(out, i)) {
        return Err(InvalidInput(format!(
            "{} is the input {}; refusing to overwrite an input with an output",
            out.display(),
            i.display()
        ))
        .into());
    }
    Ok(())
}

fn label(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

pub fn replay(args: &ReplayArgs) -> Result<()> {
    if let Some(out) = &args.html {
        check_output(out, &[&args.trace, &args.scenario])?;
    }
    let sc = load_scenario(&args.scenario)?;
    let tr = read_trace(&args.trace, &sc)?;
    if let Some(out) = &args.html {
        let run = Run { label: label(&args.trace), seed: tr.seed, events: &tr.events };
        let title = format!("{} · {} · seed {}", sc.name(), run.label, tr.seed);
        write_atomic(out, html(&sc, &title, &[run]).as_bytes())?;
    }
    if let Some(t) = args.state_at {
        let v = state::state_at(&sc, &tr.events, t);
        if args.json {
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            print!("{}", state_text(&v));
        }
    } else if args.html.is_none() {
        let end = tr.events.last().map_or(0, |e| e.t);
        println!(
            "{}: scenario {}, seed {}, {} events, last at {end} ticks",
            args.trace.display(),
            sc.name(),
            tr.seed,
            tr.events.len()
        );
    }
    Ok(())
}

/// The state JSON of `state::state_at` as a few lines of text.
fn state_text(v: &serde_json::Value) -> String {
    let s = |v: &serde_json::Value| v.as_str().unwrap_or("-").to_owned();
    let mut o = String::new();
    let _ = writeln!(o, "t {}", v["t"]);
    for m in v["machines"].as_array().into_iter().flatten() {
        let _ = writeln!(o, "machine {} {} {}", s(&m["name"]), s(&m["phase"]), s(&m["wp"]));
    }
    for b in v["buffers"].as_array().into_iter().flatten() {
        let wps: Vec<String> = b["wps"].as_array().into_iter().flatten().map(s).collect();
        let _ = writeln!(o, "buffer {} [{}]", s(&b["name"]), wps.join(" "));
    }
    for r in v["robots"].as_array().into_iter().flatten() {
        let _ = writeln!(
            o,
            "robot {} {} at {} to {} carrying {}",
            s(&r["name"]),
            s(&r["phase"]),
            s(&r["at"]),
            s(&r["to"]),
            s(&r["wp"])
        );
    }
    for p in v["parts_out"].as_array().into_iter().flatten() {
        let _ = writeln!(o, "out {} {}/{}", s(&p["type"]), p["out"], p["target"]);
    }
    o
}

pub fn compare(args: &CompareArgs) -> Result<()> {
    check_output(&args.html, &[&args.a, &args.b, &args.scenario])?;
    let sc = load_scenario(&args.scenario)?;
    let a = read_trace(&args.a, &sc)?;
    let b = read_trace(&args.b, &sc)?;
    let (la, lb) = (label(&args.a), label(&args.b));
    let title = format!("{} · {la} vs {lb}", sc.name());
    let runs = [
        Run { label: la, seed: a.seed, events: &a.events },
        Run { label: lb, seed: b.seed, events: &b.events },
    ];
    write_atomic(&args.html, html(&sc, &title, &runs).as_bytes())?;
    Ok(())
}
