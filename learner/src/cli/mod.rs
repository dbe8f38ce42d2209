//! The command line: one subcommand per job, each in its own module.

mod config_cmd;
mod eval_cmd;
mod train_cmd;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;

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
    /// Evaluate policies on the same episodes and print the table.
    Eval(eval_cmd::EvalArgs),
    /// Train MADDPG, then evaluate it against the baselines.
    Train(train_cmd::TrainArgs),
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the effective configuration as TOML, with its fingerprint.
    Show {
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// `--config FILE` and `--set key=value`, merged over the embedded defaults.
#[derive(Debug, Clone, Args, Default)]
pub struct ConfigArgs {
    /// A TOML file merged over the embedded default scenario.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one value, e.g. `--set uav.count=4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl ConfigArgs {
    pub fn load(&self) -> anyhow::Result<Config> {
        let mut b = ConfigBuilder::new();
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
        Command::Train(args) => train_cmd::run(&args),
    }
}
