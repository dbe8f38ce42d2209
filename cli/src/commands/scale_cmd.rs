//! `uavnes scale --run RUN --actors K`: asks the learner to spawn or stop actors.

use anyhow::Context;
use clap::Args;
use iceoryx2::prelude::SignalHandlingMode;
use std::time::Duration;
use uavnes_wire::{ControlClient, MAX_ACTORS, NodeRole, RunId};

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
        uavnes_wire::run::learner_alive(&run)?,
        "run {run} has no live learner (not started, or already finished)"
    );
    {
        let node =
            uavnes_wire::create_node_with(&run, NodeRole::Cli, SignalHandlingMode::Disabled)?;
        let ctl = ControlClient::open_existing(&node, &run, Duration::from_secs(3))
            .with_context(|| format!("opening the control services of run {run}"))?;
        let answer = ctl
            .scale(args.actors, Duration::from_secs(5))
            .with_context(|| format!("asking run {run} to scale"))?;
        anyhow::ensure!(
            answer.accepted,
            "the learner of run {run} declined to scale to {} actor(s) (its output says why)",
            args.actors
        );
        println!(
            "run {run} is scaling to {} actor(s); watch with `uavnes inspect --run {run}`",
            answer.target_actors
        );
    }
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::ZERO);
    Ok(())
}
