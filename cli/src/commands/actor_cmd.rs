//! `uavnes actor --run RUN [--id I]`: one actor process (hidden; the learner spawns these).

use super::ConfigArgs;
use clap::Args;
use uavnes_actor::process::{ActorOptions, run_actor};
use uavnes_actor::worker::Exit as ActorExit;
use uavnes_wire::RunId;
use uavnes_wire::signals;

#[derive(Debug, Args)]
pub struct ActorArgs {
    /// Run id of the training to join (printed by `uavnes train`).
    #[arg(long)]
    pub run: String,
    /// Actor id (default: the learner assigns a free one).
    #[arg(long)]
    pub id: Option<u32>,
    /// Run seed for this actor's random streams (default: the learner's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The run's config: pass `--config <RUN_DIR>/config.toml`, or the fingerprints differ
    /// and the learner refuses the actor.
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(args: &ActorArgs) -> anyhow::Result<()> {
    let run = RunId::new(&args.run)?;
    let config = args.config.load()?;
    signals::install();
    let r = run_actor(&ActorOptions {
        run: run.clone(),
        id: args.id,
        env: (super::extensions().env)(&config),
        config,
        seed: args.seed,
    })?;
    let why = match r.exit {
        ActorExit::Shutdown => "the learner ended the run".to_string(),
        ActorExit::Stopped => "the learner asked it to stop".to_string(),
        ActorExit::LearnerGone => "the learner is gone".to_string(),
        ActorExit::Interrupted(sig) => format!("interrupted by {}", signals::name(sig)),
    };
    println!(
        "actor {} of run {run} stopped ({why}): {} batches / {} rows delivered, {} rows undelivered, {} env steps, {} episodes, weights v{}, {} sends waited for the learner",
        r.id,
        r.batches_delivered,
        r.rows_delivered,
        r.rows_undelivered,
        r.env_steps,
        r.episodes,
        r.weights_version,
        r.sends_waited
    );
    Ok(())
}
