use crate::report::{ReportMeta, print_figures, print_table, regenerate};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A run directory (or an `eval --out` directory) holding eval.json, and map.json and
    /// metrics.csv when they were written.
    #[arg(value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
}

pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let (results, meta, figures): (_, ReportMeta, _) = regenerate(&args.run_dir)
        .with_context(|| format!("report of {}", args.run_dir.display()))?;
    print_table(&results, &meta);
    println!(
        "rewrote {dir}/eval.csv, {dir}/eval_summary.csv",
        dir = args.run_dir.display()
    );
    print_figures(&figures);
    Ok(())
}
