//! The `rmc` command-line tool: validate, inspect and simulate cells.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 invalid input or usage.

/// `println!` that returns an error instead of panicking when stdout is closed (a pipe whose
/// reader has gone: `rmc … | head -1`); `main` ends such a run quietly.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!` that returns an error instead of panicking (see `outln!`).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)?
    }};
}

mod cli;
mod exact;
mod gantt;
mod optimal;
mod output;
mod page;
mod plots;
mod reference;
mod report;
mod search;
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
    // candle reads RAYON_NUM_THREADS on every matrix product (see rmc_learners::nn): one thread
    // each, since environments are what run in parallel. Set first, while this is the only
    // thread and nothing else can be reading the environment.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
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
        // The reader of our output went away (`rmc … | head`): a normal end, as for coreutils.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(inv) = e.downcast_ref::<InvalidInput>() {
                // One problem a line (a scenario's or a config's error list), each said as one.
                for line in inv.to_string().split('\n') {
                    eprintln!("error: {line}");
                }
                ExitCode::from(2)
            } else {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        }
    }
}

/// Whether `e` comes from writing into a pipe whose reader has closed it.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
