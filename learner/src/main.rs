//! `uavnes`: train, evaluate and inspect UAV controllers for energy-saving cellular networks.
//! Errors reach the user as one line and a non-zero exit.

use clap::Parser;
use uavnes_learner::cli::{Cli, run};

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("uavnes: error: {}", one_line(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

fn one_line(e: &anyhow::Error) -> String {
    let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
    let mut out: Vec<String> = Vec::new();
    for c in chain {
        if !out.iter().any(|o| o.contains(&c)) {
            out.push(c);
        }
    }
    out.join(": ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}
