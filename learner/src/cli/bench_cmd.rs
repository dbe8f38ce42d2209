//! `uavnes bench ipc`.

use clap::Args;

#[derive(Debug, Args)]
pub struct BenchIpcArgs {}

pub fn run(_args: &BenchIpcArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
