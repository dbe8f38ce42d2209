//! `uavnes inspect`.

use clap::Args;

#[derive(Debug, Args)]
pub struct InspectArgs {}

pub fn run(_args: &InspectArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
