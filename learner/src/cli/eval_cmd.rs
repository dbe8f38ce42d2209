use super::ConfigArgs;
use crate::evaluation_report::{print_table, write_outputs};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use uavnes_envsim::baselines;
use uavnes_envsim::evaluation::evaluate;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Comma-separated policies: random, knn, greedy, all-on.
    #[arg(
        long,
        default_value = "random,knn,greedy,all-on",
        value_delimiter = ','
    )]
    pub policies: Vec<String>,
    /// Evaluation episodes (the same for every policy).
    #[arg(long, default_value_t = 15)]
    pub episodes: u32,
    /// Run seed; evaluation episode seeds derive from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the table as CSV and JSON into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    let config = args.config.load()?;
    let mut policies = Vec::new();
    for name in &args.policies {
        policies.push(baselines::by_name(name.trim(), &config).map_err(anyhow::Error::msg)?);
    }
    let bar = ProgressBar::new(u64::from(args.episodes) * policies.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} episodes {elapsed}")
            .expect("template"),
    );
    let mut results = Vec::new();
    for p in &mut policies {
        bar.set_prefix(p.name().to_string());
        results.push(evaluate(
            &config,
            p.as_mut(),
            args.episodes,
            args.seed,
            |_| bar.inc(1),
        ));
    }
    bar.finish_and_clear();
    print_table(&results, &config, args.seed);
    if let Some(dir) = &args.out {
        write_outputs(dir, &results, &config, args.seed)
            .with_context(|| format!("writing {}", dir.display()))?;
        println!("wrote {}/eval.csv, eval.json", dir.display());
    }
    Ok(())
}
