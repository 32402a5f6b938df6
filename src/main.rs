//! The `rmc` command-line tool: validate, inspect and simulate cells.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 invalid input or usage.

mod cli;
mod gantt;
mod output;
mod page;
mod plots;
mod report;
mod train;

use std::process::ExitCode;

use clap::Parser;

/// An error in what the user gave (file, flag, value): exit code 2.
#[derive(Debug)]
pub struct InvalidInput(pub String);

impl std::fmt::Display for InvalidInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InvalidInput {}

fn main() -> ExitCode {
    let args = match cli::Cli::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(inv) = e.downcast_ref::<InvalidInput>() {
                // Scenario errors come pre-formatted, one "error: …" per line.
                let msg = inv.to_string();
                if msg.starts_with("error: ") {
                    eprintln!("{msg}");
                } else {
                    eprintln!("error: {msg}");
                }
                ExitCode::from(2)
            } else {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        }
    }
}
