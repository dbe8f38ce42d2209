//! `uavnes bench ipc --actors 1,2,4 --seconds S`: the transitions path over iceoryx2 vs a
//! Unix-domain socket with serialisation vs a crossbeam channel vs memcpy, in one run;
//! `uavnes bench soak`: actors join, leave and die under a real training; `uavnes bench
//! learning`: the learning protocol over seeds.

use super::ConfigArgs;
use crate::bench_ipc::{self, BenchResult, BenchSpec};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use uavnes_learner::maddpg::actor_shape;
use uavnes_wire::{MAX_ACTORS, WireParams};

#[derive(Debug, Args)]
pub struct BenchIpcArgs {
    /// Actor counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub actors: Vec<usize>,
    /// Seconds per transport and configuration (split into --rounds interleaved rounds).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Rounds per configuration; each transport's median round is reported.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Rows per batch to measure.
    #[arg(long, value_delimiter = ',', default_value = "16,64,256")]
    pub batch_rows: Vec<usize>,
    /// Transports to measure (iceoryx2, socket, channel, zenoh).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "iceoryx2,socket,channel,zenoh"
    )]
    pub transports: Vec<String>,
    /// Rows of the learner's ring (default: the config's replay.capacity).
    #[arg(long)]
    pub ring_rows: Option<usize>,
    /// Also write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// The scenario whose row length is measured (default: the embedded one).
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(args: &BenchIpcArgs) -> anyhow::Result<()> {
    let c = args.config.load()?;
    anyhow::ensure!(
        !args.actors.is_empty() && args.actors.iter().all(|&a| (1..=MAX_ACTORS).contains(&a)),
        "--actors: each count must be in 1..={MAX_ACTORS}"
    );
    anyhow::ensure!(
        !args.batch_rows.is_empty() && args.batch_rows.iter().all(|&r| (2..=4096).contains(&r)),
        "--batch-rows: each size must be in 2..=4096"
    );
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 600.0,
        "--seconds must be in (0, 600]"
    );
    for t in &args.transports {
        anyhow::ensure!(
            ["iceoryx2", "socket", "channel", "zenoh"].contains(&t.as_str()),
            "--transports: unknown transport {t:?} (iceoryx2, socket, channel, zenoh)"
        );
    }
    let layout = super::extensions().spec(&c).layout;
    let n_params = actor_shape(&c, layout.dims.obs).n_params() * layout.dims.n_uavs;
    let ring_rows = args.ring_rows.unwrap_or(c.replay.capacity as usize);
    let max_rows = *args.batch_rows.iter().max().expect("non-empty");
    anyhow::ensure!(
        ring_rows >= max_rows,
        "--ring-rows must hold at least one batch"
    );
    let mut params = WireParams::from_config(&c, layout.len);
    params.max_batch_rows = max_rows;
    let most = *args.actors.iter().max().expect("non-empty");
    uavnes_wire::run::check_shm_space(&params, n_params, most)?;
    let spec = BenchSpec {
        row_len: layout.len,
        ring_rows,
        actors: args.actors.clone(),
        batch_rows: args.batch_rows.clone(),
        seconds: args.seconds,
        rounds: args.rounds.max(1),
        transports: args.transports.clone(),
        subscriber_buffer: c.ipc.subscriber_buffer as usize,
        n_params,
        fingerprint: c.fingerprint(),
    };
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    println!(
        "row {} f32 ({:.1} KiB), ring {} rows ({:.0} MB), {} s per transport and configuration in {} rounds, {} batches in flight per actor, {cores} cores",
        spec.row_len,
        spec.row_len as f64 * 4.0 / 1024.0,
        ring_rows,
        (ring_rows * spec.row_len * 4) as f64 / 1e6,
        args.seconds,
        spec.rounds,
        spec.subscriber_buffer
    );
    let r = bench_ipc::run(&spec, |line| eprintln!("  {line}"))?;
    print!("{}", table(&r));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&r)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct BenchSoakArgs {
    /// How long to run.
    #[arg(long, default_value_t = 180.0)]
    pub seconds: f64,
    /// Actors between the disturbances.
    #[arg(long, default_value_t = 2)]
    pub actors: u32,
    /// Actors each scale-up adds (and the scale-down removes).
    #[arg(long, default_value_t = 2)]
    pub extra: u32,
    /// Seconds of one cycle: scale up, SIGKILL one actor, scale down.
    #[arg(long, default_value_t = 6.0)]
    pub period: f64,
    /// Allowed drift of the last quarter's mean from the first's, percent.
    #[arg(long, default_value_t = 10.0)]
    pub tolerance: f64,
    /// Seconds not judged at the start (default: 10 % of --seconds, at least 10).
    #[arg(long)]
    pub warmup: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run directory (default: a temporary one, removed at the end).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also write the report (every sample) as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn soak(args: &BenchSoakArgs) -> anyhow::Result<()> {
    use crate::bench_soak::{self, SoakSpec};
    let c = args.config.load()?;
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds >= 10.0 && args.seconds <= 86_400.0,
        "--seconds must be in [10, 86400]"
    );
    anyhow::ensure!(args.actors >= 1, "--actors must be at least 1");
    anyhow::ensure!(
        args.period.is_finite() && args.period >= 1.5,
        "--period must be at least 1.5 s"
    );
    let spec = SoakSpec {
        seconds: args.seconds,
        actors: args.actors,
        extra: args.extra,
        period_s: args.period,
        tolerance_pct: args.tolerance,
        warmup_s: args.warmup.unwrap_or((args.seconds * 0.1).max(10.0)),
        seed: args.seed,
    };
    let (dir, temporary) = match &args.out {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("uavnes-soak-{}", std::process::id())),
            true,
        ),
    };
    let r = bench_soak::run(&c, &spec, &dir, |line| eprintln!("  {line}"));
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let r = r?;
    print!("{}", bench_soak::table(&r, &spec));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&r)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    anyhow::ensure!(
        r.flat && r.no_rows_lost,
        "soak verdict: {}{}",
        if r.flat { "" } else { "not flat " },
        if r.no_rows_lost { "" } else { "rows lost" }
    );
    Ok(())
}

/// The results as markdown tables (also what docs/performance.md holds).
pub fn table(r: &BenchResult) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let find = |name: &str, actors: usize, rows: usize| {
        r.throughput
            .iter()
            .find(|t| t.transport == name && t.actors == actors && t.batch_rows == rows)
    };
    let _ = writeln!(
        s,
        "\n| batch rows | actors | iceoryx2 rows/s | GB/s | of memcpy | p50 / p99 µs | slowest actor | unix socket rows/s | p50 / p99 µs | crossbeam rows/s | iox / socket | iox / crossbeam |"
    );
    let _ = writeln!(
        s,
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let dash = |t: Option<&bench_ipc::Throughput>, f: &dyn Fn(&bench_ipc::Throughput) -> String| {
        t.map_or("-".to_string(), f)
    };
    for iox in r.throughput.iter().filter(|t| t.transport == "iceoryx2") {
        let sock = find("unix socket", iox.actors, iox.batch_rows);
        let xb = find("crossbeam", iox.actors, iox.batch_rows);
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} | {:.2} | {:.0} % | {:.0} / {:.0} | {:.0} % | {} | {} | {} | {} | {} |",
            iox.batch_rows,
            iox.actors,
            iox.rows_per_s,
            iox.gb_per_s,
            100.0 * iox.gb_per_s / iox.memcpy_gb_per_s,
            iox.latency_p50_us,
            iox.latency_p99_us,
            100.0 * iox.min_actor_share,
            dash(sock, &|t| format!("{:.0}", t.rows_per_s)),
            dash(sock, &|t| format!(
                "{:.0} / {:.0}",
                t.latency_p50_us, t.latency_p99_us
            )),
            dash(xb, &|t| format!("{:.0}", t.rows_per_s)),
            dash(sock, &|t| format!("{:.1}x", iox.rows_per_s / t.rows_per_s)),
            dash(xb, &|t| format!("{:.2}x", iox.rows_per_s / t.rows_per_s)),
        );
    }
    let _ = writeln!(
        s,
        "\nCPU time of all producer and consumer threads per row moved (ns; the fill of every value is in all three):\n"
    );
    let _ = writeln!(
        s,
        "| batch rows | actors | iceoryx2 | unix socket | crossbeam | socket / iox |"
    );
    let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|");
    for iox in r.throughput.iter().filter(|t| t.transport == "iceoryx2") {
        let sock = find("unix socket", iox.actors, iox.batch_rows);
        let xb = find("crossbeam", iox.actors, iox.batch_rows);
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} | {} | {} | {} |",
            iox.batch_rows,
            iox.actors,
            iox.cpu_ns_per_row,
            dash(sock, &|t| format!("{:.0}", t.cpu_ns_per_row)),
            dash(xb, &|t| format!("{:.0}", t.cpu_ns_per_row)),
            dash(sock, &|t| format!(
                "{:.1}x",
                t.cpu_ns_per_row / iox.cpu_ns_per_row
            )),
        );
    }
    if r.throughput.iter().any(|t| t.transport == "zenoh") {
        let _ = writeln!(
            s,
            "\nZenoh over loopback TCP (what crosses hosts; CPU is the whole process's, Zenoh's runtime threads included):\n"
        );
        let _ = writeln!(
            s,
            "| batch rows | actors | zenoh rows/s | GB/s | p50 / p99 µs | CPU ns/row | iox / zenoh | socket / zenoh |"
        );
        let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|---:|---:|");
        for z in r.throughput.iter().filter(|t| t.transport == "zenoh") {
            let iox = find("iceoryx2", z.actors, z.batch_rows);
            let sock = find("unix socket", z.actors, z.batch_rows);
            let _ = writeln!(
                s,
                "| {} | {} | {:.0} | {:.2} | {:.0} / {:.0} | {:.0} | {} | {} |",
                z.batch_rows,
                z.actors,
                z.rows_per_s,
                z.gb_per_s,
                z.latency_p50_us,
                z.latency_p99_us,
                z.cpu_ns_per_row,
                dash(iox, &|t| format!("{:.1}x", t.rows_per_s / z.rows_per_s)),
                dash(sock, &|t| format!("{:.1}x", t.rows_per_s / z.rows_per_s)),
            );
        }
    }
    let _ = writeln!(
        s,
        "\nmemcpy into the ring (one thread; \"of memcpy\" compares with the same rounds):"
    );
    for (rows, g) in &r.memcpy_gb_per_s {
        let _ = writeln!(
            s,
            "- {rows}-row batches: {g:.2} GB/s (median of all rounds)"
        );
    }
    for name in ["iceoryx2", "zenoh"] {
        let runs: Vec<u64> = r
            .throughput
            .iter()
            .filter(|t| t.transport == name)
            .map(|t| t.lost)
            .collect();
        if !runs.is_empty() {
            let lost: u64 = runs.iter().sum();
            let _ = writeln!(
                s,
                "\n{name} batches lost (sequence gaps) over all runs: {lost}"
            );
        }
    }
    let _ = writeln!(
        s,
        "\n| unloaded (1 batch / 2 ms) | batch rows | send → receive p50 / p99 µs | loan → copied p50 / p99 µs |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|");
    for u in &r.unloaded {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} / {:.1} | {:.0} / {:.0} |",
            u.transport,
            u.batch_rows,
            u.send_to_receive_p50_us,
            u.send_to_receive_p99_us,
            u.loan_to_copy_p50_us,
            u.loan_to_copy_p99_us
        );
    }
    let _ = writeln!(
        s,
        "\n| weights broadcast | params | per actor p50 / p99 µs | all actors p50 / p99 µs |"
    );
    let _ = writeln!(s, "|---:|---:|---:|---:|");
    for w in &r.weights {
        let _ = writeln!(
            s,
            "| {} actor(s) | {} | {:.0} / {:.0} | {:.0} / {:.0} |",
            w.actors, w.n_params, w.p50_us, w.p99_us, w.all_p50_us, w.all_p99_us
        );
    }
    s
}

#[derive(Debug, Args)]
pub struct BenchLearningArgs {
    /// Training seeds: a range `1-7`, a list `1,3,5`, or both `1-3,9` (a claim needs 7).
    #[arg(long, default_value = "1-7")]
    pub seeds: String,
    /// Actors of each training (processes; threads with --in-process).
    #[arg(long, default_value_t = 2)]
    pub actors: u32,
    /// Actors as threads instead of processes.
    #[arg(long)]
    pub in_process: bool,
    /// Episodes of each training (default: `train.episodes`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The learner, as `train --algo`.
    #[arg(long, default_value = "maddpg", value_name = "NAME")]
    pub algo: String,
    /// Evaluation episodes of each seed (default: `train.eval_episodes`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub eval_episodes: Option<u32>,
    /// Where the runs (`seed-S/`) and the protocol's files go (default:
    /// runs/learning/<config fingerprint>). Seeds already evaluated there are read, not
    /// trained again; interrupted ones are resumed.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn learning(args: &BenchLearningArgs) -> anyhow::Result<()> {
    use crate::bench_learning::{self, LearningSpec};
    let flags = args.config.with_algo(&args.algo);
    let config = flags.load()?;
    let seeds = bench_learning::parse_seeds(&args.seeds)?;
    anyhow::ensure!(
        args.actors >= 1 && (args.in_process || args.actors <= config.ipc.max_actors),
        "--actors must be in 1..={}",
        config.ipc.max_actors
    );
    let mut train_args = vec!["--actors".to_string(), args.actors.to_string()];
    if args.in_process {
        train_args.push("--in-process".into());
    }
    if let Some(e) = args.episodes {
        train_args.extend(["--episodes".into(), e.to_string()]);
    }
    if let Some(e) = args.eval_episodes {
        train_args.extend(["--eval-episodes".into(), e.to_string()]);
    }
    if let Some(p) = &flags.preset {
        train_args.extend(["--preset".into(), p.clone()]);
    }
    if let Some(f) = &flags.config {
        // Absolute, so a run resumed from elsewhere finds it too.
        let f = std::path::absolute(f).with_context(|| format!("--config {}", f.display()))?;
        train_args.extend(["--config".into(), f.display().to_string()]);
    }
    for kv in &flags.set {
        train_args.extend(["--set".into(), kv.clone()]);
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/learning/{:016x}", config.fingerprint())));
    bench_learning::run(&LearningSpec {
        config,
        seeds,
        out,
        train_args,
    })?;
    Ok(())
}
