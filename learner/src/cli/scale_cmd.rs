//! `uavnes scale --run RUN --actors K`: asks the learner to spawn or stop actors.

use crate::supervisor;
use anyhow::Context;
use clap::Args;
use iceoryx2::prelude::SignalHandlingMode;
use std::time::Duration;
use uavnes_shared::wire::{self, Control, ControlClient, MAX_ACTORS, NodeRole, RunId};

#[derive(Debug, Args)]
pub struct ScaleArgs {
    /// Run id of the training (printed by `uavnes train`).
    #[arg(long)]
    pub run: String,
    /// Actors the training should have.
    #[arg(long)]
    pub actors: u32,
}

pub fn run(args: &ScaleArgs) -> anyhow::Result<()> {
    let run = RunId::new(&args.run)?;
    anyhow::ensure!(
        args.actors as usize <= MAX_ACTORS,
        "--actors {} exceeds the maximum of {MAX_ACTORS}",
        args.actors
    );
    anyhow::ensure!(
        supervisor::learner_alive(&run)?,
        "run {run} has no live learner (not started, or already finished)"
    );
    {
        let node = wire::create_node_with(&run, NodeRole::Cli, SignalHandlingMode::Disabled)?;
        let ctl = ControlClient::open_existing(&node, &run, Duration::from_secs(3))
            .with_context(|| format!("opening the control services of run {run}"))?;
        ctl.wait_connected(Duration::from_secs(3))?;
        let taken = ctl.send(Control::Scale {
            target_actors: args.actors,
        })?;
        anyhow::ensure!(taken, "the learner of run {run} did not take the request");
    }
    supervisor::remove_run_files_if_last(&run, Duration::ZERO);
    println!(
        "asked run {run} to scale to {} actor(s); watch with `uavnes inspect --run {run}`",
        args.actors
    );
    Ok(())
}
