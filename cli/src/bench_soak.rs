//! `uavnes bench soak --seconds S`: a real multi-process training (the learner in this
//! process, actors spawned as processes) while actors join and leave all the time: every
//! `period` the run scales up by `extra` actors, SIGKILLs one actor (the learner respawns
//! it), and scales back down. Every second it samples what would grow if something leaked:
//! this process's RSS (`VmRSS`, and `RssAnon` without the mapped shared memory) and open file
//! descriptors (`/proc/self/fd`), the bytes the run's files hold in `/dev/shm`, and the rows
//! received and dropped. The verdict: flat (the last quarter's mean within `tolerance` of the
//! first quarter's, after a warm-up) and, under `rate_limiter.on_full = "block"`, no row lost
//! (every actor that left cleanly is accounted for row by row, no sequence gaps, no drops).
//! Not in CI: it takes minutes.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use uavnes_shared::Config;
use uavnes_shared::config::OnFull;
use uavnes_wire::{RunId, WireParams};

use uavnes_learner::train::Learner;
use uavnes_learner::train::ipc::Spawner;
use uavnes_learner::train::ipc::{
    IpcOptions, IpcSummary, IpcTransport, LearnerView, Request, SharedView,
};
use uavnes_learner::train::transport::TransportError;
use uavnes_shared::durable::write_atomic;
use uavnes_wire::signals;

/// What to run.
#[derive(Debug, Clone)]
pub struct SoakSpec {
    pub seconds: f64,
    /// Actors between the disturbances.
    pub actors: u32,
    /// Actors added by each scale-up (and removed by the scale-down).
    pub extra: u32,
    /// One disturbance cycle (scale up, kill one, scale down), seconds.
    pub period_s: f64,
    /// Allowed drift of the last quarter's mean from the first quarter's, percent.
    pub tolerance_pct: f64,
    /// Samples before this are not judged (the replay fills, the allocator settles).
    pub warmup_s: f64,
    pub seed: u64,
}

/// One sample, taken every second.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sample {
    pub t_s: f64,
    pub actors: u32,
    pub rss_kib: u64,
    pub rss_anon_kib: u64,
    pub fds: u64,
    /// Bytes allocated by the run's files in /dev/shm.
    pub shm_bytes: u64,
    pub shm_files: u64,
    pub rows_received: u64,
    pub rows_dropped: u64,
    pub updates: u64,
    pub episodes: u64,
}

/// Means of one metric over the first and the last quarter (after the warm-up).
#[derive(Debug, Clone, Serialize)]
pub struct Drift {
    pub metric: &'static str,
    pub first: f64,
    pub last: f64,
    pub change_pct: f64,
    pub flat: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub samples: Vec<Sample>,
    pub scale_ups: u32,
    pub scale_downs: u32,
    pub kills: u32,
    pub joins: u32,
    pub respawns: u32,
    pub drift: Vec<Drift>,
    /// The actor count the judged samples share, and how many there are.
    pub judged_actors: u32,
    pub judged_samples: usize,
    pub actor_sessions: usize,
    /// Sessions that left cleanly and reported their counts.
    pub sessions_reported: usize,
    pub rows_sent_reported: u64,
    pub rows_received: u64,
    pub rows_after_end: u64,
    pub rows_dropped: u64,
    /// Rows clean-exit actors delivered that the learner did not receive, plus sequence gaps.
    pub rows_lost: u64,
    pub seq_gaps: u64,
    pub files_left: usize,
    pub blocking: bool,
    pub flat: bool,
    pub no_rows_lost: bool,
}

fn status_kib(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

fn open_fds() -> u64 {
    std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count() as u64)
}

/// (allocated bytes, files) of the run in /dev/shm.
fn shm_of(run: &RunId) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let files = uavnes_wire::run_files(run).unwrap_or_default();
    let shm: Vec<&PathBuf> = files
        .iter()
        .filter(|p| p.starts_with(uavnes_wire::SHM_DIR))
        .collect();
    let bytes = shm
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.blocks() * 512)
        .sum();
    (bytes, shm.len() as u64)
}

fn drift(metric: &'static str, v: &[f64], tol_pct: f64, slack: f64) -> Drift {
    let q = (v.len() / 4).max(1);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len().max(1) as f64;
    let first = mean(&v[..q.min(v.len())]);
    let last = mean(&v[v.len().saturating_sub(q)..]);
    let change_pct = if first > 0.0 {
        100.0 * (last - first) / first
    } else {
        0.0
    };
    Drift {
        metric,
        first,
        last,
        change_pct,
        flat: last <= first * (1.0 + tol_pct / 100.0) + slack,
    }
}

/// Runs the soak in `run_dir` (created; the caller removes it).
pub fn run(
    config: &Config,
    spec: &SoakSpec,
    run_dir: &Path,
    mut log: impl FnMut(&str),
) -> anyhow::Result<SoakReport> {
    let run = uavnes_wire::run::new_run_id();
    std::fs::create_dir_all(run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let config_path = std::path::absolute(run_dir.join("config.toml"))?;
    write_atomic(&config_path, config.to_toml().as_bytes())?;
    let mut learner = Learner::with_extensions(
        config.clone(),
        &crate::commands::extensions(),
        spec.seed,
        run_dir.to_path_buf(),
    )?;
    let params = WireParams::from_config(config, learner.layout.len);
    let n_params = learner.maddpg.actor_params_len();
    let most = spec.actors + spec.extra;
    anyhow::ensure!(
        most <= config.ipc.max_actors,
        "--actors + --extra = {most} exceeds ipc.max_actors = {}",
        config.ipc.max_actors
    );
    uavnes_wire::run::check_shm_space(&params, n_params, most as usize)?;
    signals::install();
    let mut transport = IpcTransport::start(IpcOptions {
        run: run.clone(),
        config: config.clone(),
        run_seed: spec.seed,
        row_len: learner.layout.len,
        n_params,
        spawner: Some(Spawner {
            exe: std::env::current_exe().context("locating this executable")?,
            run: run.clone(),
            config_path,
            seed: spec.seed,
            log_dir: run_dir.to_path_buf(),
        }),
        actors: spec.actors,
        min_actors: 0,
    })
    .with_context(|| format!("starting run {run}"))?;
    log(&format!(
        "soak run {run}: {} actor(s), +{} every {:.0} s with one SIGKILL, {:.0} s",
        spec.actors, spec.extra, spec.period_s, spec.seconds
    ));
    let view: Rc<RefCell<SharedView>> = transport.view();
    let t0 = Instant::now();
    let mut samples: Vec<Sample> = Vec::new();
    let mut next_sample = t0;
    let mut next_event = t0 + Duration::from_secs_f64(spec.period_s / 3.0);
    let (mut step, mut ups, mut downs, mut kills, mut joins) = (0u32, 0u32, 0u32, 0u32, 0u32);
    let mut ended = false;
    let result = learner.run(&mut transport, u64::MAX, |l, _| {
        let mut v = view.borrow_mut();
        v.learner = LearnerView::of(l);
        for m in v.transport.messages.drain(..) {
            if m.contains(" joined;") {
                joins += 1;
            }
        }
        let now = Instant::now();
        if now >= next_event && !ended {
            next_event = now + Duration::from_secs_f64(spec.period_s / 3.0);
            let r = match step % 3 {
                0 => {
                    ups += 1;
                    Request::Scale(most)
                }
                1 => {
                    kills += 1;
                    Request::Kill(kills % spec.actors.max(1))
                }
                _ => {
                    downs += 1;
                    Request::Scale(spec.actors)
                }
            };
            step += 1;
            v.requests.push(r);
        }
        if now >= next_sample {
            next_sample += Duration::from_secs(1);
            let (shm_bytes, shm_files) = shm_of(&run);
            let s = Sample {
                t_s: t0.elapsed().as_secs_f64(),
                actors: v.transport.actors_connected,
                rss_kib: status_kib("VmRSS:"),
                rss_anon_kib: status_kib("RssAnon:"),
                fds: open_fds(),
                shm_bytes,
                shm_files,
                rows_received: l.counters.rows_received,
                rows_dropped: l.counters.rows_dropped,
                updates: l.counters.updates,
                episodes: l.counters.episodes,
            };
            if samples.len().is_multiple_of(10) {
                log(&row(&s, samples.last()));
            }
            samples.push(s);
        }
        if !ended && t0.elapsed().as_secs_f64() >= spec.seconds {
            ended = true;
            v.requests.push(Request::End);
        }
    });
    if let Err(e) = result
        && !matches!(
            e.downcast_ref::<TransportError>(),
            Some(TransportError::Interrupted(_))
        )
    {
        let _ = transport.finish(Duration::from_secs(5));
        return Err(e);
    }
    let respawns = view.borrow().transport.respawns;
    let summary = transport.finish(Duration::from_secs(5));
    drop(transport);
    Ok(report(
        config,
        spec,
        samples,
        &summary,
        &learner,
        [ups, downs, kills, joins, respawns],
    ))
}

fn row(s: &Sample, prev: Option<&Sample>) -> String {
    let rate = prev.map_or(0.0, |p| {
        (s.rows_received - p.rows_received) as f64 / (s.t_s - p.t_s).max(1e-9)
    });
    format!(
        "t {:>5.0} s  actors {:>2}  RSS {:>6.1} MiB (anon {:>6.1})  fds {:>3}  shm {:>6.1} MiB in {:>3} files  rows {:>9} ({:>7.0}/s)  dropped {}  updates {}",
        s.t_s,
        s.actors,
        s.rss_kib as f64 / 1024.0,
        s.rss_anon_kib as f64 / 1024.0,
        s.fds,
        s.shm_bytes as f64 / (1 << 20) as f64,
        s.shm_files,
        s.rows_received,
        rate,
        s.rows_dropped,
        s.updates
    )
}

fn report(
    config: &Config,
    spec: &SoakSpec,
    samples: Vec<Sample>,
    s: &IpcSummary,
    learner: &Learner,
    [scale_ups, scale_downs, kills, joins, respawns]: [u32; 5],
) -> SoakReport {
    // Shared memory and descriptors follow the number of actors connected at the moment:
    // compare samples taken with the same number (the most frequent one).
    let after: Vec<&Sample> = samples.iter().filter(|x| x.t_s >= spec.warmup_s).collect();
    let mut counts = [0usize; uavnes_wire::MAX_ACTORS + 1];
    for x in &after {
        counts[(x.actors as usize).min(uavnes_wire::MAX_ACTORS)] += 1;
    }
    let modal = (0..counts.len()).max_by_key(|&k| counts[k]).unwrap_or(0) as u32;
    let judged: Vec<&Sample> = after
        .iter()
        .copied()
        .filter(|x| x.actors == modal)
        .collect();
    let col = |f: &dyn Fn(&Sample) -> f64| judged.iter().map(|x| f(x)).collect::<Vec<f64>>();
    let tol = spec.tolerance_pct;
    let drift = vec![
        drift("RSS KiB", &col(&|x| x.rss_kib as f64), tol, 0.0),
        drift("RSS anon KiB", &col(&|x| x.rss_anon_kib as f64), tol, 0.0),
        // A handful of descriptors come and go with the actors being spawned right then.
        drift("open fds", &col(&|x| x.fds as f64), tol, 2.0),
        drift("shm bytes", &col(&|x| x.shm_bytes as f64), tol, 0.0),
    ];
    let reported: Vec<_> = s.actors.iter().filter(|a| a.reported.is_some()).collect();
    let lost: u64 = reported
        .iter()
        .map(|a| {
            let d = a.reported.map_or(0, |r| r.rows_delivered);
            d.abs_diff(a.rows_received + a.rows_after_end)
        })
        .sum::<u64>()
        + s.seq_gaps;
    let blocking = config.rate_limiter.on_full == OnFull::Block;
    let judged_samples = judged.len();
    let flat = judged_samples >= 8 && drift.iter().all(|d| d.flat);
    let no_rows_lost = lost == 0 && (!blocking || learner.counters.rows_dropped == 0);
    SoakReport {
        samples,
        scale_ups,
        scale_downs,
        kills,
        joins,
        respawns,
        drift,
        judged_actors: modal,
        judged_samples,
        actor_sessions: s.actors.len(),
        sessions_reported: reported.len(),
        rows_sent_reported: s.rows_sent_reported,
        rows_received: s.rows_received,
        rows_after_end: s.rows_after_end,
        rows_dropped: learner.counters.rows_dropped,
        rows_lost: lost,
        seq_gaps: s.seq_gaps,
        files_left: s.files_left.len(),
        blocking,
        flat,
        no_rows_lost,
    }
}

/// The report as markdown (what docs/reliability.md holds).
pub fn table(r: &SoakReport, spec: &SoakSpec) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let n = r.samples.len();
    let _ = writeln!(
        s,
        "soak: {:.0} s, {} samples (judged after {:.0} s), {} scale-ups, {} scale-downs, {} SIGKILLs, {} respawns, {} joins, {} actor sessions",
        spec.seconds,
        n,
        spec.warmup_s,
        r.scale_ups,
        r.scale_downs,
        r.kills,
        r.respawns,
        r.joins,
        r.actor_sessions
    );
    let _ = writeln!(
        s,
        "\njudged: {} samples taken with {} actors connected\n\n| metric | first quarter | last quarter | change | flat (±{:.0} %) |",
        r.judged_samples, r.judged_actors, spec.tolerance_pct
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---|");
    for d in &r.drift {
        let _ = writeln!(
            s,
            "| {} | {:.0} | {:.0} | {:+.1} % | {} |",
            d.metric,
            d.first,
            d.last,
            d.change_pct,
            if d.flat { "yes" } else { "NO" }
        );
    }
    let _ = writeln!(
        s,
        "\nrows: sent {} (actors that left cleanly: {} of {} sessions), received {} + {} after the end, dropped {}, lost {} (sequence gaps {}); files left {}",
        r.rows_sent_reported,
        r.sessions_reported,
        r.actor_sessions,
        r.rows_received,
        r.rows_after_end,
        r.rows_dropped,
        r.rows_lost,
        r.seq_gaps,
        r.files_left
    );
    let _ = writeln!(
        s,
        "verdict: {}; {}",
        if r.flat {
            "flat"
        } else {
            "NOT flat (see the table)"
        },
        if r.no_rows_lost {
            if r.blocking {
                "no row lost (blocking)"
            } else {
                "no row lost by the wire (drop setting: drops are counted, not lost)"
            }
        } else {
            "ROWS LOST"
        }
    );
    s
}
