use super::ConfigArgs;
use crate::evaluation_report::{print_table, write_atomic, write_outputs};
use crate::train::checkpoint;
use crate::train::in_process::InProcess;
use crate::train::{Learner, metrics::Totals};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;
use uavnes_actor::{ActorNets, Decentralised};
use uavnes_envsim::baselines;
use uavnes_envsim::evaluation::{PolicyEvaluation, evaluate};
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Episodes to train in total (over all actors).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Run seed: every random stream derives from it and the actor id.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run directory (default runs/<timestamp>).
    #[arg(long, value_name = "RUN_DIR")]
    pub out: Option<PathBuf>,
    /// Actors: threads with --in-process.
    #[arg(long, default_value_t = 2)]
    pub actors: u32,
    /// Actors as threads over channels instead of processes over shared memory.
    #[arg(long)]
    pub in_process: bool,
    /// Continue the run in RUN_DIR from its last checkpoint.
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// Evaluation episodes at the end (0: none).
    #[arg(long)]
    pub eval_episodes: Option<u32>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.in_process,
        "multi-process training over iceoryx2 is not available in this build yet: use --in-process"
    );
    anyhow::ensure!(args.actors >= 1, "--actors must be at least 1");
    let (config, run_dir, seed, resume) = match &args.resume {
        Some(dir) => {
            let state = checkpoint::read_state(dir)?;
            anyhow::ensure!(
                args.config.config.is_none() && args.config.set.is_empty(),
                "--resume uses the run's own config; --config / --set are not allowed with it"
            );
            let c = ConfigBuilder::new()
                .text(
                    &dir.join(checkpoint::STATE_FILE).display().to_string(),
                    &state.config_toml,
                )
                .build()?;
            (c, dir.clone(), state.run_seed, true)
        }
        None => {
            let c = args.config.load()?;
            let dir = args.out.clone().unwrap_or_else(default_run_dir);
            anyhow::ensure!(
                !dir.join(checkpoint::STATE_FILE).exists(),
                "{} already holds a run: use --resume {} or another --out",
                dir.display(),
                dir.display()
            );
            (c, dir, args.seed, false)
        }
    };
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    write_atomic(&run_dir.join("config.toml"), config.to_toml().as_bytes())?;
    let target = args.episodes.unwrap_or(config.train.episodes);
    let mut learner = Learner::new(config.clone(), seed, run_dir.clone())?;
    if resume {
        checkpoint::load(&run_dir, &mut learner)?;
        println!(
            "resuming {} at episode {}, update {}",
            run_dir.display(),
            learner.counters.episodes,
            learner.counters.updates
        );
    }
    println!(
        "run {} (seed {seed}, {} actor threads, {target} episodes, config {:016x})",
        run_dir.display(),
        args.actors,
        config.fingerprint()
    );
    let mut transport = InProcess::start(
        &config,
        &learner.layout,
        &learner.actor_shape(),
        args.actors as usize,
        seed,
    );
    let bar = ProgressBar::new(target);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} ep {elapsed_precise} eta {eta} {msg}")
            .expect("template"),
    );
    bar.set_position(learner.counters.episodes);
    let t0 = Instant::now();
    let (u0, r0) = (learner.counters.updates, learner.counters.rows_received);
    let mut last_draw = Instant::now();
    let result = learner.run(&mut transport, target, |l: &Learner, t: &Totals| {
        if last_draw.elapsed().as_millis() >= 250 {
            last_draw = Instant::now();
            let dt = t0.elapsed().as_secs_f64().max(1e-9);
            bar.set_position(l.counters.episodes);
            bar.set_message(format!(
                "cov {:.1}% r/step {:.3} | {:.0} upd/s {:.0} rows/s | dropped {}",
                100.0 * t.coverage_ema,
                t.reward_ema,
                (l.counters.updates - u0) as f64 / dt,
                (l.counters.rows_received - r0) as f64 / dt,
                l.counters.rows_dropped
            ));
        }
    });
    transport.stop();
    bar.finish_and_clear();
    result?;
    println!(
        "trained {} episodes, {} updates in {:.1} s; checkpoint in {}",
        learner.counters.episodes,
        learner.counters.updates,
        learner.counters.wall_s,
        run_dir.join("checkpoint").display()
    );
    let episodes = args.eval_episodes.unwrap_or(config.train.eval_episodes);
    if episodes > 0 {
        evaluate_run(&config, &learner, episodes, seed, &run_dir)?;
    }
    Ok(())
}

fn default_run_dir() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!("runs/{secs}-{}", std::process::id()))
}

/// The trained policy and the baselines on the same evaluation episodes.
pub fn evaluate_run(
    config: &Config,
    learner: &Learner,
    episodes: u32,
    seed: u64,
    run_dir: &Path,
) -> anyhow::Result<()> {
    let mut params = Vec::new();
    learner.maddpg.actor_params(&mut params);
    let nets = ActorNets::from_flat(
        &learner.actor_shape(),
        learner.layout.dims.n_uavs,
        &params,
        learner.counters.weights_version,
    )?;
    let mut trained = Decentralised::new(nets, learner.layout.dims.obs);
    let mut results: Vec<PolicyEvaluation> =
        vec![evaluate(config, &mut trained, episodes, seed, |_| {})];
    for name in baselines::BASELINES {
        let mut p = baselines::by_name(name, config).map_err(anyhow::Error::msg)?;
        results.push(evaluate(config, p.as_mut(), episodes, seed, |_| {}));
    }
    print_table(&results, config, seed);
    write_outputs(run_dir, &results, config, seed)?;
    println!(
        "wrote {}/eval.csv, eval.json, metrics.csv",
        run_dir.display()
    );
    Ok(())
}
