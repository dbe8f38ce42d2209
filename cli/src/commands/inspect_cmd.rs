//! `uavnes inspect --run RUN [--json]`: attaches to a running training's `stats` service and
//! shows per-actor throughput, batches in flight, drops and policy lag, the learner's update
//! rate and rate limiter, and the run's shared-memory segments. Rates are differences of two
//! snapshots (the learner publishes every 0.5 s), so `--json` waits for two.

use anyhow::Context;
use clap::Args;
use iceoryx2::prelude::SignalHandlingMode;
use std::time::{Duration, Instant};
use uavnes_shared::Config;
use uavnes_wire::signals;
use uavnes_wire::{
    HostStats, HostsSubscriber, LearnerStats, MAX_ACTORS, NodeRole, Recv, RunId, StatsSubscriber,
    WireParams,
};

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Run id of the training (printed by `uavnes train`).
    #[arg(long)]
    pub run: String,
    /// Print one snapshot as JSON and exit.
    #[arg(long)]
    pub json: bool,
    /// Refresh period of the live view, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
}

/// One shared-memory file of the run.
#[derive(Debug, Clone, serde::Serialize)]
struct Segment {
    name: String,
    bytes: u64,
}

fn segments(run: &RunId) -> Vec<Segment> {
    let mut out: Vec<Segment> = uavnes_wire::run_files(run)
        .unwrap_or_default()
        .into_iter()
        .filter(|p| p.starts_with(uavnes_wire::SHM_DIR))
        .map(|p| Segment {
            bytes: std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0),
            name: p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        })
        .collect();
    out.sort_by(|a, b| b.bytes.cmp(&a.bytes).then(a.name.cmp(&b.name)));
    out
}

/// Waits for a snapshot newer than `after_ns` (at most `timeout`); None on timeout or signal.
fn next_snapshot(
    sub: &StatsSubscriber,
    after_ns: u64,
    timeout: Duration,
) -> anyhow::Result<Option<LearnerStats>> {
    let start = Instant::now();
    loop {
        if let Recv::Msg(s) = sub.latest()?
            && s.time_ns > after_ns
        {
            return Ok(Some(s));
        }
        if start.elapsed() >= timeout || signals::requested().is_some() {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Rates between two snapshots.
struct Rates {
    dt: f64,
}

impl Rates {
    fn per_s(&self, a: u64, b: u64) -> f64 {
        b.saturating_sub(a) as f64 / self.dt
    }
}

/// The remote hosts of a learner with `--listen`, rates between two snapshots of the hub's.
fn hosts_json(prev: Option<&HostStats>, cur: Option<&HostStats>) -> serde_json::Value {
    let Some(records) = cur.and_then(|c| c.records().ok()) else {
        return serde_json::Value::Array(Vec::new());
    };
    let cur = cur.expect("records came from it");
    let dt = prev
        .map(|p| cur.time_ns.saturating_sub(p.time_ns) as f64 / 1e9)
        .filter(|&dt| dt > 0.0);
    let before = |name: &str| {
        prev.and_then(|p| p.records().ok())
            .and_then(|r| r.iter().find(|h| h.host() == Some(name)).copied())
    };
    let rate = |a: u64, b: Option<u64>| match (dt, b) {
        (Some(dt), Some(b)) => a.saturating_sub(b) as f64 / dt,
        _ => 0.0,
    };
    let hosts = records.iter().map(|h| {
        let name = h.host().unwrap_or("?");
        let p = before(name);
        let state = ["connected", "left", "lost"][(h.state as usize).min(2)];
        serde_json::json!({
            "host": name,
            "gateway_pid": h.gateway_pid,
            "state": state,
            "actors": (0..64).filter(|i| h.actors & (1 << i) != 0).collect::<Vec<u32>>(),
            "rows": h.rows,
            "rows_per_s": rate(h.rows, p.map(|p| p.rows)),
            "mb_in_per_s": rate(h.bytes_in, p.map(|p| p.bytes_in)) / 1e6,
            "mb_out_per_s": rate(h.bytes_out, p.map(|p| p.bytes_out)) / 1e6,
            "rtt_ms": (h.rtt_us != u64::MAX).then(|| h.rtt_us as f64 / 1e3),
        })
    });
    serde_json::Value::Array(hosts.collect())
}

fn snapshot_json(prev: &LearnerStats, cur: &LearnerStats, run: &RunId) -> serde_json::Value {
    let r = Rates {
        dt: (cur.time_ns.saturating_sub(prev.time_ns) as f64 / 1e9).max(1e-9),
    };
    let row_bytes = f64::from(cur.row_len) * 4.0;
    let mut actors = Vec::new();
    let mut lags = Vec::new();
    for i in 0..MAX_ACTORS {
        let known = cur.actor_rows[i] > 0 || cur.is_connected(i) || cur.actor_pid[i] != 0;
        if !known {
            continue;
        }
        let rows_s = r.per_s(prev.actor_rows[i], cur.actor_rows[i]);
        let lag = cur
            .weights_version
            .saturating_sub(cur.actor_policy_version[i]);
        if cur.is_connected(i) {
            lags.push(lag);
        }
        actors.push(serde_json::json!({
            "id": i,
            "pid": cur.actor_pid[i],
            "connected": cur.is_connected(i),
            "rows": cur.actor_rows[i],
            "batches": cur.actor_batches[i],
            "rows_per_s": rows_s,
            "mb_per_s": rows_s * row_bytes / 1e6,
            "batches_in_flight": cur.actor_batches_sent[i].saturating_sub(cur.actor_batches[i]),
            "drops": cur.actor_drops[i],
            "seq_gaps": cur.actor_seq_gaps[i],
            "policy_version": cur.actor_policy_version[i],
            "policy_lag": lag,
            "env_steps": cur.actor_env_steps[i],
            "respawns": cur.actor_respawns[i],
            "worst_batch_latency_ms": cur.actor_worst_latency_ns[i] as f64 / 1e6,
        }));
    }
    let lag = if lags.is_empty() {
        serde_json::Value::Null
    } else {
        serde_json::json!({
            "min": lags.iter().min(),
            "avg": lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            "max": lags.iter().max(),
        })
    };
    let segs = segments(run);
    serde_json::json!({
        "run": run.as_str(),
        "learner_pid": cur.learner_pid,
        "fingerprint": format!("{:016x}", cur.fingerprint),
        "actors_connected": cur.actors_connected,
        "respawns": cur.actor_respawns.iter().map(|&r| u64::from(r)).sum::<u64>(),
        "episodes": cur.episodes,
        "updates": cur.learner_updates,
        "updates_per_s": r.per_s(prev.learner_updates, cur.learner_updates),
        "rows_received": cur.rows_received,
        "rows_per_s": r.per_s(prev.rows_received, cur.rows_received),
        "rows_dropped": cur.rows_dropped,
        "batches_rejected": cur.batches_rejected,
        "batches_rejected_by_cause": uavnes_wire::RejectCause::ALL
            .iter()
            .map(|c| (c.name().to_string(), cur.batches_rejected_by_cause[*c as usize].into()))
            .collect::<serde_json::Map<String, serde_json::Value>>(),
        "rows_nonfinite": cur.rows_nonfinite,
        "updates_refused": cur.updates_refused,
        "samples_per_insert": cur.samples_per_insert,
        "replay_size": cur.replay_size,
        "replay_capacity": cur.replay_capacity,
        "weights_version": cur.weights_version,
        "rate_limiter_blocked_s": cur.rate_limiter_blocked_ns as f64 / 1e9,
        "sample_blocked_s": cur.sample_blocked_ns as f64 / 1e9,
        "policy_lag": lag,
        "actors": actors,
        "shm": {
            "estimate_bytes": cur.shm_estimate_bytes,
            "total_bytes": segs.iter().map(|s| s.bytes).sum::<u64>(),
            "segments": segs,
        },
    })
}

fn render(v: &serde_json::Value) -> String {
    use std::fmt::Write;
    let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
    let u = |k: &str| v[k].as_u64().unwrap_or(0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "run {}  learner pid {}  config {}  (Ctrl-C quits)",
        v["run"].as_str().unwrap_or(""),
        u("learner_pid"),
        v["fingerprint"].as_str().unwrap_or("")
    );
    let _ = writeln!(
        s,
        "episodes {}  updates {} ({:.0}/s)  rows {} ({:.0}/s)  dropped {}  rejected {}  respawns {}",
        u("episodes"),
        u("updates"),
        f("updates_per_s"),
        u("rows_received"),
        f("rows_per_s"),
        u("rows_dropped"),
        u("batches_rejected"),
        u("respawns")
    );
    let _ = writeln!(
        s,
        "replay {}/{}  samples/insert {:.2}  weights v{}  rate limiter: inserts blocked {:.1} s, sampling waited {:.1} s",
        u("replay_size"),
        u("replay_capacity"),
        f("samples_per_insert"),
        u("weights_version"),
        f("rate_limiter_blocked_s"),
        f("sample_blocked_s")
    );
    let lag = &v["policy_lag"];
    let _ = writeln!(
        s,
        "policy lag min/avg/max: {}",
        if lag.is_null() {
            "-".to_string()
        } else {
            format!(
                "{}/{:.1}/{}",
                lag["min"].as_u64().unwrap_or(0),
                lag["avg"].as_f64().unwrap_or(0.0),
                lag["max"].as_u64().unwrap_or(0)
            )
        }
    );
    let _ = writeln!(
        s,
        "\n{:>5} {:>8} {:>5} {:>10} {:>8} {:>9} {:>6} {:>5} {:>8} {:>4} {:>11}",
        "actor",
        "pid",
        "conn",
        "rows/s",
        "MB/s",
        "in flight",
        "drops",
        "gaps",
        "policy",
        "lag",
        "worst ms"
    );
    for a in v["actors"].as_array().into_iter().flatten() {
        let g = |k: &str| a[k].as_u64().unwrap_or(0);
        let h = |k: &str| a[k].as_f64().unwrap_or(0.0);
        let _ = writeln!(
            s,
            "{:>5} {:>8} {:>5} {:>10.0} {:>8.1} {:>9} {:>6} {:>5} {:>8} {:>4} {:>11.2}",
            g("id"),
            g("pid"),
            if a["connected"].as_bool() == Some(true) {
                "yes"
            } else {
                "no"
            },
            h("rows_per_s"),
            h("mb_per_s"),
            g("batches_in_flight"),
            g("drops"),
            g("seq_gaps"),
            g("policy_version"),
            g("policy_lag"),
            h("worst_batch_latency_ms")
        );
    }
    let hosts = v["hosts"].as_array().cloned().unwrap_or_default();
    if !hosts.is_empty() {
        let _ = writeln!(
            s,
            "\n{:<16} {:>8} {:>10} {:<12} {:>10} {:>8} {:>8} {:>8}",
            "host", "gateway", "state", "actors", "rows/s", "MB/s in", "MB/s out", "rtt ms"
        );
        for h in &hosts {
            let actors: Vec<String> = h["actors"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|a| a.to_string())
                .collect();
            let _ = writeln!(
                s,
                "{:<16} {:>8} {:>10} {:<12} {:>10.0} {:>8.2} {:>8.2} {:>8}",
                h["host"].as_str().unwrap_or(""),
                h["gateway_pid"].as_u64().unwrap_or(0),
                h["state"].as_str().unwrap_or(""),
                actors.join(","),
                h["rows_per_s"].as_f64().unwrap_or(0.0),
                h["mb_in_per_s"].as_f64().unwrap_or(0.0),
                h["mb_out_per_s"].as_f64().unwrap_or(0.0),
                h["rtt_ms"]
                    .as_f64()
                    .map_or("-".to_string(), |r| format!("{r:.2}"))
            );
        }
    }
    let shm = &v["shm"];
    let segs = shm["segments"].as_array().cloned().unwrap_or_default();
    let _ = writeln!(
        s,
        "\nshared memory: {} segments, {:.1} MiB mapped (estimate {:.1} MiB); largest:",
        segs.len(),
        shm["total_bytes"].as_u64().unwrap_or(0) as f64 / 1048576.0,
        shm["estimate_bytes"].as_u64().unwrap_or(0) as f64 / 1048576.0
    );
    for seg in segs.iter().take(6) {
        let _ = writeln!(
            s,
            "  {:>10.1} KiB  {}",
            seg["bytes"].as_u64().unwrap_or(0) as f64 / 1024.0,
            seg["name"].as_str().unwrap_or("")
        );
    }
    s
}

pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    let run = RunId::new(&args.run)?;
    anyhow::ensure!(
        uavnes_wire::run::learner_alive(&run)?,
        "run {run} is not running (no live learner; check the id `uavnes train` printed)"
    );
    anyhow::ensure!(
        args.interval.is_finite() && args.interval >= 0.1,
        "--interval must be at least 0.1 s"
    );
    signals::install();
    let result = watch(&run, args);
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::ZERO);
    result
}

fn watch(run: &RunId, args: &InspectArgs) -> anyhow::Result<()> {
    let node = uavnes_wire::create_node_with(run, NodeRole::Inspect, SignalHandlingMode::Disabled)?;
    // The stats service's settings do not depend on the run's config; any params open it.
    let c = Config::default_scenario();
    let params = WireParams::from_config(&c, uavnes_shared::RowLayout::from_config(&c).len);
    let sub = StatsSubscriber::open(&node, run, &params, None)
        .with_context(|| format!("attaching to the stats of run {run}"))?;
    let hosts_sub = HostsSubscriber::open(&node, run)
        .with_context(|| format!("attaching to the hosts of run {run}"))?;
    let mut hosts: (Option<HostStats>, Option<HostStats>) = (None, None);
    let take_hosts =
        |hosts: &mut (Option<HostStats>, Option<HostStats>)| -> anyhow::Result<serde_json::Value> {
            if let Some(h) = hosts_sub.latest()? {
                hosts.0 = hosts.1.take();
                hosts.1 = Some(h);
            }
            Ok(hosts_json(hosts.0.as_ref(), hosts.1.as_ref()))
        };
    let wait = Duration::from_secs(3);
    let mut prev = next_snapshot(&sub, 0, wait)?
        .with_context(|| format!("run {run} published no statistics within {wait:?}"))?;
    if args.json {
        let cur = next_snapshot(&sub, prev.time_ns, wait)?
            .with_context(|| format!("run {run} stopped publishing statistics"))?;
        let mut v = snapshot_json(&prev, &cur, run);
        v["hosts"] = take_hosts(&mut hosts)?;
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let period = Duration::from_secs_f64(args.interval);
    let mut last_alive_check = Instant::now();
    loop {
        let Some(cur) = next_snapshot(&sub, prev.time_ns, period.max(Duration::from_secs(2)))?
        else {
            if signals::requested().is_some() {
                return Ok(());
            }
            if !uavnes_wire::run::learner_alive(run)? {
                println!("run {run} ended");
                return Ok(());
            }
            continue;
        };
        // Rates over at least one period.
        if Duration::from_nanos(cur.time_ns.saturating_sub(prev.time_ns))
            + Duration::from_millis(50)
            < period
        {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        }
        let mut v = snapshot_json(&prev, &cur, run);
        v["hosts"] = take_hosts(&mut hosts)?;
        print!("\x1b[2J\x1b[H{}", render(&v));
        use std::io::Write;
        let _ = std::io::stdout().flush();
        prev = cur;
        if last_alive_check.elapsed() > Duration::from_secs(2) {
            last_alive_check = Instant::now();
            if !uavnes_wire::run::learner_alive(run)? {
                println!("run {run} ended");
                return Ok(());
            }
        }
        if signals::requested().is_some() {
            return Ok(());
        }
    }
}
