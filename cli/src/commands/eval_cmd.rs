use super::ConfigArgs;
use crate::report::{ReportMeta, print_figures, print_table, write_outputs};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use uavnes_learner::policy_evaluation::{self, TRAINED, check_dims, evaluate_policies};
use uavnes_learner::train::checkpoint;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Comma-separated policies: maddpg (needs --checkpoint), random, knn, greedy, all-on.
    /// Default: the baselines, and maddpg first with --checkpoint.
    #[arg(long, value_delimiter = ',')]
    pub policies: Vec<String>,
    /// A trained run directory: adds its MADDPG policy (deterministic, no noise), evaluated on
    /// the run's own config unless --scenario is given.
    #[arg(long, value_name = "RUN_DIR")]
    pub checkpoint: Option<PathBuf>,
    /// Evaluate the checkpoint's policy on this scenario instead (a TOML merged over the
    /// embedded defaults, like --config); refused if its observation or fleet size differs.
    #[arg(long, value_name = "FILE", requires = "checkpoint")]
    pub scenario: Option<PathBuf>,
    /// Evaluation episodes (the same for every policy). Default: the config's
    /// train.eval_episodes.
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Run seed; evaluation episode seeds derive from it. Default: the run's seed with
    /// --checkpoint (the episodes `train` evaluated on), else 1.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the tables (CSV, JSON) and the figures into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let ext = super::extensions();
    let actors = match &args.checkpoint {
        Some(dir) => Some(
            checkpoint::load_actors(dir, &ext)
                .with_context(|| format!("loading the checkpoint of {}", dir.display()))?,
        ),
        None => None,
    };
    let config = match (&actors, &args.scenario) {
        (Some(a), scenario) => {
            anyhow::ensure!(
                args.config.config.is_none() && args.config.preset.is_none(),
                "with --checkpoint the run's own config is used: give another scenario with --scenario FILE (--set still applies)"
            );
            let dir = args.checkpoint.as_ref().expect("actors come from it");
            let mut b = match scenario {
                Some(file) => ext.config_builder().file(file)?,
                None => ext.config_builder().text(
                    &dir.join(checkpoint::STATE_FILE).display().to_string(),
                    &a.config.to_toml(),
                ),
            };
            for s in &args.config.set {
                b = b.set(s);
            }
            let c = b.build().context("configuration refused")?;
            check_dims(a, &ext.spec(&c).layout.dims).with_context(|| match scenario {
                Some(f) => format!("cannot evaluate {} on {}", dir.display(), f.display()),
                None => format!("cannot evaluate {}", dir.display()),
            })?;
            c
        }
        (None, _) => args.config.load()?,
    };
    let episodes = args.episodes.unwrap_or(config.train.eval_episodes);
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let seed = args
        .seed
        .unwrap_or_else(|| actors.as_ref().map_or(1, |a| a.run_seed));
    let names: Vec<String> = if !args.policies.is_empty() {
        args.policies.iter().map(|p| p.trim().to_string()).collect()
    } else if actors.is_some() {
        policy_evaluation::all_policies()
    } else {
        policy_evaluation::all_policies()
            .into_iter()
            .filter(|p| p != TRAINED)
            .collect()
    };
    if let Some(a) = &actors {
        println!(
            "checkpoint {}: {} trained episodes, weights version {}",
            args.checkpoint
                .as_ref()
                .expect("actors come from it")
                .display(),
            a.episodes,
            a.weights_version
        );
    }
    let bar = ProgressBar::new(u64::from(episodes) * names.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} episodes {elapsed}")
            .expect("template"),
    );
    let spec = ext.spec(&config);
    let results = evaluate_policies(
        &config,
        &spec.env,
        &names,
        actors.as_ref(),
        episodes,
        seed,
        |p, _| {
            bar.set_prefix(p.to_string());
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let meta = ReportMeta::of(&config, seed);
    print_table(&results, &meta);
    if let Some(dir) = &args.out {
        let figures = write_outputs(dir, &results, &meta)
            .with_context(|| format!("writing {}", dir.display()))?;
        println!(
            "wrote {dir}/eval.csv, eval_summary.csv, eval.json, map.json",
            dir = dir.display()
        );
        print_figures(&figures);
    }
    Ok(())
}
