//! The command line: one subcommand per job, each in its own module.

mod actor_cmd;
mod bench_cmd;
mod clean_cmd;
mod config_cmd;
mod eval_cmd;
mod gateway_cmd;
mod inspect_cmd;
mod report_cmd;
mod scale_cmd;
mod train_cmd;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use uavnes_learner::extensions::Extensions;
use uavnes_shared::Config;

#[derive(Debug, Parser)]
#[command(
    name = "uavnes",
    version,
    about = "UAV-assisted network energy saving: MADDPG over iceoryx2"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Show the effective configuration.
    Config {
        #[command(subcommand)]
        what: ConfigCommand,
    },
    /// Evaluate policies on the same episodes and print the table (a trained one with
    /// --checkpoint RUN_DIR).
    Eval(eval_cmd::EvalArgs),
    /// Redraw every figure and rewrite eval.csv of a run from its CSV/JSON, running nothing.
    Report(report_cmd::ReportArgs),
    /// Train MADDPG, then evaluate it against the baselines.
    Train(train_cmd::TrainArgs),
    /// One actor process of a running training (normally spawned by `train`; start one by
    /// hand to add an actor to a running training).
    #[command(hide = true)]
    Actor(actor_cmd::ActorArgs),
    /// Ask a running training to spawn or stop actors until it has K.
    Scale(scale_cmd::ScaleArgs),
    /// Serve this host's actors to a learner on another host (`train --listen`), over Zenoh.
    Gateway(gateway_cmd::GatewayArgs),
    /// Live view of a running training: actors, throughput, lag, rate limiter, shared memory.
    Inspect(inspect_cmd::InspectArgs),
    /// Remove the shared-memory files runs whose processes are dead left behind (never a
    /// live run's); without --run or --all, list them.
    Clean(clean_cmd::CleanArgs),
    /// Measure the transports, the system under churn, and learning over seeds.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Transitions over iceoryx2 vs a Unix socket vs a crossbeam channel vs memcpy.
    Ipc(bench_cmd::BenchIpcArgs),
    /// Actors join, leave and are killed for S seconds: learner RSS, fds and shared memory
    /// stay flat, no row is lost (minutes; not in CI).
    Soak(bench_cmd::BenchSoakArgs),
    /// The learning protocol: train a configuration on seeds 1–7, evaluate each run against
    /// the baselines on the same episodes, and print mean ± 95 % CI over the seeds (minutes
    /// per seed).
    Learning(bench_cmd::BenchLearningArgs),
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the effective configuration as TOML, with its fingerprint.
    Show {
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// `--preset NAME`, `--config FILE` and `--set key=value`, merged in that order over the
/// embedded defaults.
#[derive(Debug, Clone, Args, Default)]
pub struct ConfigArgs {
    /// A named overlay merged first: `paper` (the paper's 25 000 episodes and schedule); with
    /// the lab built in also `teacher` and `climb`.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// A TOML file merged over the embedded default scenario.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one value, e.g. `--set uav.count=4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// What this build links beside the product: the lab's seams with the `lab` feature.
pub fn extensions() -> Extensions {
    #[cfg(feature = "lab")]
    {
        uavnes_lab::EXTENSIONS
    }
    #[cfg(not(feature = "lab"))]
    {
        Extensions::CORE
    }
}

impl ConfigArgs {
    /// These flags with the learner `algo` chosen: `maddpg` (the core's) changes nothing;
    /// another name is the lab's `lab.algo` (a build without the lab refuses it).
    pub fn with_algo(&self, algo: &str) -> ConfigArgs {
        let mut c = self.clone();
        if algo != "maddpg" {
            c.set.push(format!("lab.algo={algo}"));
        }
        c
    }

    pub fn load(&self) -> anyhow::Result<Config> {
        let mut b = extensions().config_builder();
        if let Some(name) = &self.preset {
            b = b.preset(name)?;
        }
        if let Some(path) = &self.config {
            b = b.file(path)?;
        }
        for s in &self.set {
            b = b.set(s);
        }
        b.build().context("configuration refused")
    }
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Config {
            what: ConfigCommand::Show { config },
        } => config_cmd::show(&config),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Report(args) => report_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args),
        Command::Actor(args) => actor_cmd::run(&args),
        Command::Scale(args) => scale_cmd::run(&args),
        Command::Gateway(args) => gateway_cmd::run(&args),
        Command::Inspect(args) => inspect_cmd::run(&args),
        Command::Clean(args) => clean_cmd::run(&args),
        Command::Bench {
            what: BenchCommand::Ipc(args),
        } => bench_cmd::run(&args),
        Command::Bench {
            what: BenchCommand::Soak(args),
        } => bench_cmd::soak(&args),
        Command::Bench {
            what: BenchCommand::Learning(args),
        } => bench_cmd::learning(&args),
    }
}

/// The `uavnes` binary: parse, run, and report an error as one line with a non-zero exit.
pub fn main_entry() -> ExitCode {
    // iceoryx2 reports recoverable conditions (stale nodes it cleans up, a port that went
    // away) as warnings on stderr; we handle them. IOX2_LOG_LEVEL overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(&e),
    };
    if let Some(threads) = gemm_threads(&cli.command) {
        // SAFETY: nothing has spawned a thread yet (argument parsing is single-threaded).
        unsafe { uavnes_shared::nn::gemm::cap_threads_unless_chosen(threads) };
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("uavnes: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// GEMM threads per product: one for training and actors. The learner's update runs its
/// agents on threads of its own (`train --learner-threads`); matrixmultiply's threading waits
/// by yielding and cost 2× at these shapes (docs/performance.md). Other commands keep
/// matrixmultiply's default.
fn gemm_threads(command: &Command) -> Option<usize> {
    match command {
        Command::Train(_) | Command::Actor(_) => Some(1),
        _ => None,
    }
}

/// Help and version as clap prints them; a command-line error as one line (clap's own message
/// has a tip and the usage on further lines) with clap's exit status 2.
fn usage_error(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        e.exit();
    }
    let text = e.to_string();
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("bad command line");
    let first = first.strip_prefix("error: ").unwrap_or(first);
    let usage = text
        .lines()
        .map(str::trim)
        .find_map(|l| l.strip_prefix("Usage: "))
        .map_or_else(|| " (try --help)".to_string(), |u| format!(" (usage: {u})"));
    eprintln!("uavnes: error: {first}{usage}");
    ExitCode::from(2)
}

/// The error chain as one line, without repeating a cause its context already quotes.
pub fn one_line(e: &anyhow::Error) -> String {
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
