//! Prints the generated scaling cell of about N stations (`benches/common`) as a RON scenario
//! file, for the tools that read cells from files: `line_cell 102 > lines.ron` (the
//! 102-station cell of 14 flow lines that the SimPy and nexosim comparisons run).

#[path = "../benches/common/mod.rs"]
mod common;

fn main() {
    let stations = std::env::args().nth(1).and_then(|n| n.parse::<usize>().ok());
    let Some(stations) = stations.filter(|&n| n > 0) else {
        eprintln!("usage: line_cell <stations>");
        std::process::exit(2);
    };
    print!("{}", common::line_cell_ron(stations));
}
