//! `uavnes scale --run RUN --actors K [--host H]`: asks the learner to spawn or stop actors,
//! or, with `--host`, the gateway of host H to start or stop actors on its host.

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
    /// Actors the training should have (with --host: that host should run).
    #[arg(long)]
    pub actors: u32,
    /// A remote host of the run (its gateway's name, as `uavnes inspect` lists it).
    #[arg(long)]
    pub host: Option<String>,
}

/// The hub's number for a connected host named `name` (+ 1: what `Scale` addresses).
fn host_address(
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    run: &RunId,
    name: &str,
) -> anyhow::Result<u32> {
    let sub = uavnes_wire::HostsSubscriber::open(node, run)?;
    let start = std::time::Instant::now();
    let stats = loop {
        if let Some(s) = sub.latest()? {
            break s;
        }
        anyhow::ensure!(
            start.elapsed() < Duration::from_secs(3),
            "run {run} has no remote hosts (its learner was not started with --listen)"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let records = stats.records()?;
    let hit = records
        .iter()
        .find(|h| h.state == 0 && h.host() == Some(name));
    match hit {
        Some(h) => Ok(h.index + 1),
        None => {
            let names: Vec<&str> = records
                .iter()
                .filter(|h| h.state == 0)
                .filter_map(|h| h.host())
                .collect();
            anyhow::bail!("run {run} has no connected host {name:?} (connected: {names:?})")
        }
    }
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
        let host = match &args.host {
            Some(h) => host_address(&node, &run, h)?,
            None => 0,
        };
        let answer = ctl
            .scale_host(host, args.actors, Duration::from_secs(5))
            .with_context(|| format!("asking run {run} to scale"))?;
        let who = match &args.host {
            Some(h) => format!("the gateway of host {h:?}"),
            None => "the learner".to_string(),
        };
        anyhow::ensure!(
            answer.accepted,
            "{who} of run {run} declined to scale to {} actor(s) (heading for {}; its output says why)",
            args.actors,
            answer.target_actors
        );
        println!(
            "{who} of run {run} is scaling to {} actor(s); watch with `uavnes inspect --run {run}`",
            answer.target_actors
        );
    }
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::ZERO);
    Ok(())
}
