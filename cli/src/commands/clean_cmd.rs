//! `uavnes clean [--run ID | --all]`: removes the iceoryx2 files (in /dev/shm and under
//! /tmp/iceoryx2) that runs with dead processes left, e.g. after a SIGKILL of the learner and
//! its actors together. A run with a live process is never touched: that is refused.

use clap::Args;
use uavnes_wire::RunId;

#[derive(Debug, Args)]
pub struct CleanArgs {
    /// The run whose files to remove.
    #[arg(long, conflicts_with = "all")]
    pub run: Option<String>,
    /// Every run with files left whose processes are all dead (live runs are skipped).
    #[arg(long)]
    pub all: bool,
}

/// Processes of the run that may be alive, as "pid 12 (uavnes/r/learner)".
fn live_processes(run: &RunId) -> anyhow::Result<Vec<String>> {
    Ok(uavnes_wire::run_nodes(run)?
        .into_iter()
        .filter(|n| n.may_be_alive())
        .map(|n| {
            format!(
                "pid {} ({})",
                n.pid.map_or("?".to_string(), |p| p.to_string()),
                n.name.as_deref().unwrap_or("?")
            )
        })
        .collect())
}

fn remove(run: &RunId) -> anyhow::Result<usize> {
    let report = uavnes_wire::remove_run_files(run)?;
    for f in &report.files_removed {
        println!("removed {}", f.display());
    }
    println!(
        "run {run}: removed {} file(s){}",
        report.files_removed.len(),
        if report.dead_nodes_removed > 0 {
            format!(" ({} dead node(s) cleaned)", report.dead_nodes_removed)
        } else {
            String::new()
        }
    );
    Ok(report.files_removed.len())
}

pub fn run(args: &CleanArgs) -> anyhow::Result<()> {
    if let Some(r) = &args.run {
        let run = RunId::new(r)?;
        let live = live_processes(&run)?;
        anyhow::ensure!(
            live.is_empty(),
            "run {run} is live ({}): not removing its files; stop the run first",
            live.join(", ")
        );
        remove(&run)?;
        return Ok(());
    }
    let runs = uavnes_wire::runs_with_files();
    if runs.is_empty() {
        println!("no run has files left");
        return Ok(());
    }
    for run in runs {
        let live = live_processes(&run)?;
        let files = uavnes_wire::run_files(&run)?.len();
        if !live.is_empty() {
            println!(
                "run {run}: live ({}), {files} file(s); skipped",
                live.join(", ")
            );
        } else if args.all {
            remove(&run)?;
        } else {
            println!("run {run}: dead, {files} file(s) left (remove: uavnes clean --run {run})");
        }
    }
    Ok(())
}
