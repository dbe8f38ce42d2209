use super::ConfigArgs;
use crate::report::evaluate_run;
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use uavnes_learner::policy_evaluation::actors_of;
use uavnes_learner::train::checkpoint;
use uavnes_learner::train::in_process::InProcess;
use uavnes_learner::train::ipc::Spawner;
use uavnes_learner::train::ipc::{IpcOptions, IpcSummary, IpcTransport, LearnerView};
use uavnes_learner::train::transport::TransportError;
use uavnes_learner::train::{Learner, metrics::Totals};
use uavnes_shared::Config;
use uavnes_shared::durable::write_atomic;
use uavnes_wire::signals;
use uavnes_wire::{RunId, WireParams};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Episodes to train in total, over all actors (default: `train.episodes`, 1 000; with
    /// --resume, the run's own target).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Run seed: every random stream derives from it and the actor id.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run directory (default runs/<timestamp>).
    #[arg(long, value_name = "RUN_DIR")]
    pub out: Option<PathBuf>,
    /// Actors: processes over iceoryx2 shared memory (threads with --in-process).
    #[arg(long, default_value_t = 2)]
    pub actors: u32,
    /// Actors as threads over channels instead of processes over shared memory.
    #[arg(long)]
    pub in_process: bool,
    /// Run id (names the iceoryx2 services; what `actor`, `scale` and `inspect` take).
    /// Default: a fresh one, printed at start.
    #[arg(long, conflicts_with = "in_process")]
    pub run: Option<String>,
    /// Continue the run in RUN_DIR from its last checkpoint.
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// Evaluation episodes at the end (0: none).
    #[arg(long)]
    pub eval_episodes: Option<u32>,
    /// The learner: `maddpg` (the product), or with the lab built in `option_dqn` (the same
    /// as `--set lab.algo=NAME`).
    #[arg(long, default_value = "maddpg", value_name = "NAME")]
    pub algo: String,
    /// Threads of the learner's update (its agents' steps run in parallel; the result is the
    /// same bit for bit). Default: every core in lockstep, where the actors wait while the
    /// learner updates; free-running, the cores the actors leave; at least 1.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub learner_threads: Option<u32>,
    /// Take actors of other hosts too: their gateways (`uavnes gateway`) connect here over
    /// Zenoh. PORT (127.0.0.1), HOST:PORT or tcp/HOST:PORT. Gateways must present the run key
    /// (`--key-file`, default RUN_DIR/net.key, made here).
    #[arg(long, value_name = "ADDR", conflicts_with = "in_process")]
    pub listen: Option<String>,
    /// The run key gateways must present (default: RUN_DIR/net.key, made if missing).
    #[arg(long, value_name = "FILE", requires = "listen")]
    pub key_file: Option<PathBuf>,
    /// A Zenoh config file for --listen (TLS certificates, interfaces).
    #[arg(long, value_name = "FILE", requires = "listen")]
    pub zenoh_config: Option<PathBuf>,
    /// Lockstep: the first round waits until this many actors have joined (a gateway's among
    /// them), so that a run with remote actors is the all-local run of the same actor ids.
    #[arg(long, value_name = "N")]
    pub min_actors: Option<u32>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The network hub of `--listen`: the run key (RUN_DIR/net.key unless given) and the listener.
fn start_hub(
    args: &TrainArgs,
    config: &Config,
    params: &WireParams,
    n_params: usize,
    seed: u64,
    run_dir: &Path,
    run: &RunId,
) -> anyhow::Result<Option<uavnes_net::Hub>> {
    let Some(addr) = &args.listen else {
        return Ok(None);
    };
    let listen = uavnes_net::Endpoint::parse(addr)?;
    uavnes_net::link::report_zenoh_events(20);
    let (key, key_path) = match &args.key_file {
        Some(p) => (uavnes_net::key::read(p)?, p.clone()),
        None => {
            let p = run_dir.join("net.key");
            let k = if p.exists() {
                uavnes_net::key::read(&p)?
            } else {
                uavnes_net::key::write_new(&p)?
            };
            (k, p)
        }
    };
    let hub = uavnes_net::Hub::start(uavnes_net::HubOptions {
        run: run.clone(),
        params: params.clone(),
        n_params,
        run_seed: seed,
        key,
        listen: listen.clone(),
        zenoh_config: args.zenoh_config.clone(),
        peer_timeout: Duration::from_millis(config.ipc.peer_timeout_ms),
        heartbeat: Duration::from_millis(config.ipc.heartbeat_ms),
    })
    .with_context(|| format!("listening on {listen}"))?;
    println!(
        "  other hosts: uavnes gateway --run {run} --connect {listen} --key-file {} --config <a copy of config.toml> --ids ...",
        key_path.display()
    );
    Ok(Some(hub))
}

/// The update's threads: `--learner-threads`, else every core in lockstep (the actors wait
/// while the learner updates), else the cores the actors leave.
fn learner_threads(args: &TrainArgs, config: &Config) -> usize {
    if let Some(n) = args.learner_threads {
        return n as usize;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if config.train.lockstep {
        cores
    } else {
        cores.saturating_sub(args.actors as usize).max(1)
    }
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.actors >= 1, "--actors must be at least 1");
    // Validate the run id before anything is written.
    let run_id = match &args.run {
        Some(r) => Some(RunId::new(r)?),
        None => None,
    };
    let ext = super::extensions();
    let (config, run_dir, seed, resume) = match &args.resume {
        Some(dir) => {
            anyhow::ensure!(
                args.config.config.is_none()
                    && args.config.set.is_empty()
                    && args.config.preset.is_none()
                    && args.algo == "maddpg",
                "--resume uses the run's own config; --config / --set / --preset / --algo are not allowed with it"
            );
            let (state, c) = checkpoint::read_run(dir, &ext)?;
            (c, dir.clone(), state.run_seed, true)
        }
        None => {
            let c = args.config.with_algo(&args.algo).load()?;
            let dir = args.out.clone().unwrap_or_else(default_run_dir);
            anyhow::ensure!(
                !dir.join(checkpoint::STATE_FILE).exists(),
                "{} already holds a run: use --resume {} or another --out",
                dir.display(),
                dir.display()
            );
            (c, dir, args.seed, false)
        }
    };
    if let Some(algo) = (ext.algo)(&config) {
        return train_algo(args, &config, &ext, algo, &run_dir, seed);
    }
    anyhow::ensure!(
        args.in_process || args.actors <= config.ipc.max_actors,
        "--actors {} exceeds ipc.max_actors = {}",
        args.actors,
        config.ipc.max_actors
    );
    let mut learner = Learner::with_extensions(config.clone(), &ext, seed, run_dir.clone())?;
    learner.maddpg.set_threads(learner_threads(args, &config));
    // Everything that can refuse the run comes before the first write to the run directory.
    if resume {
        checkpoint::load(&run_dir, &mut learner)?;
    }
    if let Some(episodes) = args.episodes {
        learner.target_episodes = episodes;
    }
    let target = learner.target_episodes;
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    write_atomic(&run_dir.join("config.toml"), config.to_toml().as_bytes())?;
    if resume {
        let metrics = run_dir.join("metrics.csv");
        let dropped =
            uavnes_learner::train::metrics::truncate_to(&metrics, learner.counters.episodes)
                .with_context(|| format!("trimming {}", metrics.display()))?;
        println!(
            "resuming {} at episode {}, update {}{}",
            run_dir.display(),
            learner.counters.episodes,
            learner.counters.updates,
            if dropped > 0 {
                format!(
                    " ({dropped} episode(s) logged after the checkpoint dropped from metrics.csv)"
                )
            } else {
                String::new()
            }
        );
    }
    let interrupted = if args.in_process {
        train_in_process(args, &config, &mut learner, target, seed, &run_dir)?
    } else {
        let run = run_id.unwrap_or_else(uavnes_wire::run::new_run_id);
        train_ipc(args, &config, &mut learner, target, seed, &run_dir, run)?
    };
    if let Some(sig) = interrupted {
        // Asked to stop: a checkpoint is written and the actors are stopped; that is a
        // success (exit 0), with the way to continue.
        eprintln!(
            "uavnes: interrupted by {sig}: training stopped at episode {}, update {}; checkpoint in {} (continue with --resume {})",
            learner.counters.episodes,
            learner.counters.updates,
            run_dir.join("checkpoint").display(),
            run_dir.display()
        );
        return Ok(());
    }
    println!(
        "trained {} episodes, {} updates in {:.1} s; checkpoint in {}",
        learner.counters.episodes,
        learner.counters.updates,
        learner.counters.wall_s,
        run_dir.join("checkpoint").display()
    );
    let episodes = args.eval_episodes.unwrap_or(config.train.eval_episodes);
    if episodes > 0 {
        // Its report lists every figure, the training curves included.
        evaluate_run(
            &config,
            &learner.spec.env,
            &actors_of(&learner),
            episodes,
            seed,
            &run_dir,
        )?;
    } else {
        let figures = crate::report::figures::training_curve(
            &run_dir.join("metrics.csv"),
            &run_dir,
            Some(config.maddpg.lr_decay_episode),
        )
        .context("training-curve figure")?;
        crate::report::print_figures(&figures);
    }
    Ok(())
}

/// A learner other than MADDPG (`lab.algo`): trained in this process, then evaluated with the
/// baselines as MADDPG is. It keeps no checkpoint, so it cannot be resumed or re-evaluated
/// with `eval --checkpoint`.
fn train_algo(
    args: &TrainArgs,
    config: &Config,
    ext: &uavnes_learner::extensions::Extensions,
    algo: uavnes_learner::extensions::Algo,
    run_dir: &Path,
    seed: u64,
) -> anyhow::Result<()> {
    let spec = ext.spec(config);
    let episodes = args.episodes.unwrap_or(config.train.episodes);
    std::fs::create_dir_all(run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    write_atomic(&run_dir.join("config.toml"), config.to_toml().as_bytes())?;
    println!(
        "training {} for {episodes} episodes in this process (--actors does not apply), seed {seed}, into {}",
        algo.name,
        run_dir.display()
    );
    let t0 = Instant::now();
    let mut last = Instant::now();
    let mut progress = |done: u64, t: &Totals| {
        if last.elapsed() >= PLAIN_PROGRESS_EVERY || done == episodes {
            last = Instant::now();
            println!(
                "episode {done}/{episodes}, {:.0} s: cov {:.1}% r/step {:.3}",
                t0.elapsed().as_secs_f64(),
                100.0 * t.coverage_ema,
                t.reward_ema
            );
        }
    };
    let metrics = run_dir.join("metrics.csv");
    let weights = run_dir.join(uavnes_learner::train::checkpoint::POLICY_FILE);
    let mut policy = (algo.train)(&mut uavnes_learner::extensions::AlgoRun {
        config,
        env: &spec.env,
        seed,
        episodes,
        metrics_csv: &metrics,
        weights: &weights,
        progress: &mut progress,
    })
    .with_context(|| format!("training {}", algo.name))?;
    println!(
        "trained {episodes} episodes in {:.1} s; weights in {}",
        t0.elapsed().as_secs_f64(),
        weights.display()
    );
    let n = args.eval_episodes.unwrap_or(config.train.eval_episodes);
    if n > 0 {
        crate::report::evaluate_policy_run(config, &spec.env, policy.as_mut(), n, seed, run_dir)?;
    }
    Ok(())
}

/// How often a training whose output is not a terminal (a log file) prints a progress line.
const PLAIN_PROGRESS_EVERY: Duration = Duration::from_secs(30);

/// A training's progress: a bar on a terminal, or else a plain line every
/// [`PLAIN_PROGRESS_EVERY`], so that a long run shows progress wherever its output goes.
struct Progress {
    bar: ProgressBar,
    last_plain: Instant,
    last_draw: Option<Instant>,
    /// When and at which counters this process's training began (rates are this session's).
    t0: Instant,
    updates0: u64,
    rows0: u64,
}

impl Progress {
    fn new(learner: &Learner, target: u64) -> Progress {
        let bar = ProgressBar::new(target);
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:30} {pos}/{len} ep {elapsed_precise} eta {eta} {msg}",
            )
            .expect("template"),
        );
        bar.set_position(learner.counters.episodes);
        Progress {
            bar,
            last_plain: Instant::now(),
            last_draw: None,
            t0: Instant::now(),
            updates0: learner.counters.updates,
            rows0: learner.counters.rows_received,
        }
    }

    /// True at most every 250 ms: when to redraw.
    fn due(&mut self) -> bool {
        let due = self
            .last_draw
            .is_none_or(|t| t.elapsed() >= Duration::from_millis(250));
        if due {
            self.last_draw = Some(Instant::now());
        }
        due
    }

    /// Coverage and reward (moving averages), updates and rows per second.
    fn rates(&self, l: &Learner, t: &Totals) -> String {
        let dt = self.t0.elapsed().as_secs_f64().max(1e-9);
        format!(
            "cov {:.1}% r/step {:.3} | {:.0} upd/s {:.0} rows/s",
            100.0 * t.coverage_ema,
            t.reward_ema,
            (l.counters.updates - self.updates0) as f64 / dt,
            (l.counters.rows_received - self.rows0) as f64 / dt,
        )
    }

    fn show(&mut self, episodes: u64, msg: String) {
        self.bar.set_position(episodes);
        if !self.bar.is_hidden() {
            self.bar.set_message(msg);
        } else if self.last_plain.elapsed() >= PLAIN_PROGRESS_EVERY {
            self.last_plain = Instant::now();
            let len = self.bar.length().unwrap_or(0);
            println!(
                "episode {episodes}/{len}, {:.0} s: {msg}",
                self.bar.elapsed().as_secs_f64()
            );
        }
    }
}

/// The signal a training was interrupted by, if it was (after its checkpoint was written).
fn interrupted_by(result: &anyhow::Result<()>) -> Option<&'static str> {
    match result {
        Err(e) => match e.downcast_ref::<TransportError>() {
            Some(TransportError::Interrupted(sig)) => Some(sig),
            _ => None,
        },
        Ok(()) => None,
    }
}

fn train_in_process(
    args: &TrainArgs,
    config: &Config,
    learner: &mut Learner,
    target: u64,
    seed: u64,
    run_dir: &Path,
) -> anyhow::Result<Option<&'static str>> {
    signals::install();
    println!(
        "run {} (seed {seed}, {} actor threads, {target} episodes, config {:016x})",
        run_dir.display(),
        args.actors,
        config.fingerprint()
    );
    let mut transport = InProcess::start(
        config,
        &learner.spec,
        &learner.actor_shape(),
        args.actors as usize,
        seed,
    );
    let mut progress = Progress::new(learner, target);
    let result = learner.run(&mut transport, target, |l: &Learner, t: &Totals| {
        if progress.due() {
            let msg = format!(
                "{} | dropped {}",
                progress.rates(l, t),
                l.counters.rows_dropped
            );
            progress.show(l.counters.episodes, msg);
        }
    });
    transport.stop();
    progress.bar.finish_and_clear();
    let interrupted = interrupted_by(&result);
    if interrupted.is_some() {
        learner.checkpoint()?;
        return Ok(interrupted);
    }
    result.map(|()| None)
}

/// The learner process over iceoryx2: spawns `--actors` copies of this executable as actor
/// processes, trains, then stops them and removes the run's shared memory.
#[allow(clippy::too_many_arguments)]
fn train_ipc(
    args: &TrainArgs,
    config: &Config,
    learner: &mut Learner,
    target: u64,
    seed: u64,
    run_dir: &Path,
    run: RunId,
) -> anyhow::Result<Option<&'static str>> {
    anyhow::ensure!(
        args.actors <= config.ipc.max_actors,
        "--actors {} exceeds ipc.max_actors = {}",
        args.actors,
        config.ipc.max_actors
    );
    let params = WireParams::from_config(config, learner.layout.len);
    let n_params = learner.maddpg.actor_params_len();
    uavnes_wire::run::check_shm_space(&params, n_params, args.actors as usize)?;
    let exe = std::env::current_exe().context("locating this executable to spawn actors")?;
    let config_path = std::path::absolute(run_dir.join("config.toml"))
        .context("absolute path of the run's config.toml")?;
    signals::install();
    println!(
        "run id {run}: {} actor processes, {target} episodes, seed {seed}, config {:016x}, dir {}",
        args.actors,
        config.fingerprint(),
        run_dir.display()
    );
    println!(
        "  add an actor: uavnes actor --run {run} --config {}   watch: uavnes inspect --run {run}   scale: uavnes scale --run {run} --actors K",
        config_path.display()
    );
    let mut transport = IpcTransport::start(IpcOptions {
        run: run.clone(),
        config: config.clone(),
        run_seed: seed,
        row_len: learner.layout.len,
        n_params,
        spawner: Some(Spawner {
            exe,
            run: run.clone(),
            config_path,
            seed,
            log_dir: run_dir.to_path_buf(),
        }),
        actors: args.actors,
        min_actors: args.min_actors.unwrap_or(0),
    })
    .with_context(|| format!("starting run {run}"))?;
    let hub = start_hub(args, config, &params, n_params, seed, run_dir, &run)?;
    let view = transport.view();
    let mut progress = Progress::new(learner, target);
    let result = learner.run(&mut transport, target, |l: &Learner, t: &Totals| {
        let mut v = view.borrow_mut();
        v.learner = LearnerView::of(l);
        let remote = hub.as_ref().map(|h| h.take_messages()).unwrap_or_default();
        for m in v.transport.messages.drain(..).chain(remote) {
            // A hidden bar (output not a terminal) drops `println`: print plainly then.
            if progress.bar.is_hidden() {
                println!("{m}");
            } else {
                progress.bar.println(m);
            }
        }
        if progress.due() {
            let lag = match v.transport.lag {
                Some((lo, mean, hi)) => format!("lag {lo}/{mean:.1}/{hi}"),
                None => "lag -".into(),
            };
            let respawns = match v.transport.respawns {
                0 => String::new(),
                n => format!(" respawns {n}"),
            };
            let msg = format!(
                "{} | {} actors {lag}{respawns} | dropped {}",
                progress.rates(l, t),
                v.transport.actors_connected,
                l.counters.rows_dropped
            );
            progress.show(l.counters.episodes, msg);
        }
    });
    progress.bar.finish_and_clear();
    let interrupted = interrupted_by(&result);
    if interrupted.is_some() {
        learner.checkpoint()?;
    }
    let mut hub = hub;
    let mut hub_view = None;
    let summary = transport.finish_then(Duration::from_secs(5), &mut || {
        hub_view = hub.take().map(uavnes_net::Hub::stop);
    });
    let remote = hub_view
        .as_ref()
        .map(|v| v.messages.clone())
        .unwrap_or_default();
    for m in view.borrow_mut().transport.messages.drain(..).chain(remote) {
        println!("{m}");
    }
    if let Some(v) = &hub_view {
        for h in &v.hosts {
            println!(
                "gateway {}: {} batches / {} rows relayed, {:.1} MB in, {:.1} MB out, {}",
                h.host,
                h.batches,
                h.rows,
                h.bytes_in as f64 / 1e6,
                h.bytes_out as f64 / 1e6,
                h.state
            );
        }
    }
    drop(transport);
    write_summary(run_dir, &summary, learner)?;
    if interrupted.is_some() {
        return Ok(interrupted);
    }
    result.map(|()| None)
}

/// `RUN_DIR/ipc_summary.json`: every actor's rows, sent (its own count) and received.
fn write_summary(run_dir: &Path, s: &IpcSummary, learner: &Learner) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "ipc": s,
        "learner": {
            "rows_received": learner.counters.rows_received,
            "rows_dropped": learner.counters.rows_dropped,
            "rows_nonfinite": learner.counters.rows_nonfinite,
            "updates_refused": learner.counters.updates_refused,
            "updates": learner.counters.updates,
            "episodes": learner.counters.episodes,
            "weights_version": learner.counters.weights_version,
        },
    });
    let path = run_dir.join("ipc_summary.json");
    write_atomic(&path, serde_json::to_string_pretty(&json)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "run {}: {} actor session(s); rows sent {} (actors' count), received {} + {} after the end, dropped {}, sequence gaps {}; {}; shared memory {}",
        s.run,
        s.actors.len(),
        s.rows_sent_reported,
        s.rows_received,
        s.rows_after_end,
        learner.counters.rows_dropped,
        s.seq_gaps,
        if s.all_rows_accounted {
            "every row accounted for"
        } else {
            "not every actor reported (see ipc_summary.json)"
        },
        if s.files_left.is_empty() {
            "cleaned up".to_string()
        } else {
            format!("{} file(s) left", s.files_left.len())
        }
    );
    Ok(())
}

fn default_run_dir() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!("runs/{secs}-{}", std::process::id()))
}
