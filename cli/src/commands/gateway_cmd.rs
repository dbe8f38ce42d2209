//! `uavnes gateway --run RUN --connect HOST:PORT --key-file KEY --ids 1,2`: serves this host's
//! actors to a learner on another host over Zenoh (see `docs/distributed.md`).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use uavnes_learner::train::ipc::Spawner;
use uavnes_net::gateway::{self, GatewayExit, GatewayOptions};
use uavnes_net::{Endpoint, key};
use uavnes_wire::{RunId, signals};

use super::ConfigArgs;

#[derive(Debug, Args)]
pub struct GatewayArgs {
    /// Run id of the training (printed by `uavnes train`).
    #[arg(long)]
    pub run: String,
    /// The learner's `--listen` address: PORT (127.0.0.1), HOST:PORT or tcp/HOST:PORT.
    #[arg(long, value_name = "ADDR")]
    pub connect: String,
    /// The run key: a copy of the learner's RUN_DIR/net.key.
    #[arg(long, value_name = "FILE")]
    pub key_file: PathBuf,
    /// Actor ids this host runs, e.g. `1,2` (none: only actors started by hand).
    #[arg(long, value_delimiter = ',', value_name = "IDS")]
    pub ids: Vec<u32>,
    /// How many of the ids to start now (default: all); `uavnes scale --host` moves it.
    #[arg(long, value_name = "N", requires = "ids")]
    pub actors: Option<usize>,
    /// This host's name in the run (default: the machine's host name).
    #[arg(long)]
    pub host: Option<String>,
    /// Where the actors' config and logs go (default runs/gateway-<run>-<host>).
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// An iceoryx2 domain of this host's own (`UAVNES_IPC_DOMAIN`): stands for another host on
    /// the learner's machine (tests, benchmarks).
    #[arg(long, value_name = "NAME")]
    pub domain: Option<String>,
    /// A Zenoh config file (TLS certificates, interfaces).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// The run's config: pass the learner's `--config <RUN_DIR>/config.toml` (or the same
    /// flags), or the fingerprints differ and the learner refuses the gateway.
    #[command(flatten)]
    pub config: ConfigArgs,
}

fn machine_host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = if rc == 0 {
        String::from_utf8_lossy(&buf[..end]).into_owned()
    } else {
        "host".into()
    };
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '-'
            }
        })
        .take(64)
        .collect()
}

pub fn run(args: &GatewayArgs) -> anyhow::Result<()> {
    if let Some(d) = &args.domain {
        uavnes_wire::validate_domain(d).map_err(|e| anyhow::anyhow!("--domain: {e}"))?;
        // SAFETY: set before any other thread exists (the CLI has not started one yet); the
        // actors this gateway spawns inherit it.
        unsafe { std::env::set_var(uavnes_wire::IPC_DOMAIN_VAR, d) };
    }
    let run = RunId::new(&args.run)?;
    let connect = Endpoint::parse(&args.connect)?;
    uavnes_net::link::report_zenoh_events(20);
    let key = key::read(&args.key_file)?;
    let config = args.config.load()?;
    let host = args.host.clone().unwrap_or_else(machine_host_name);
    let env = (super::extensions().env)(&config);
    let (_, params, n_params) = uavnes_actor::process::wire_sizes(&config, &env);
    if let Some(n) = args.actors {
        anyhow::ensure!(
            n <= args.ids.len(),
            "--actors {n}: more than the {} id(s) of --ids",
            args.ids.len()
        );
    }
    for &id in &args.ids {
        anyhow::ensure!(
            id < config.ipc.max_actors,
            "--ids: actor id {id} is not below ipc.max_actors = {}",
            config.ipc.max_actors
        );
    }
    let dir = args
        .dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/gateway-{run}-{host}")));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let config_path = std::path::absolute(dir.join("config.toml"))?;
    uavnes_shared::durable::write_atomic(&config_path, config.to_toml().as_bytes())
        .with_context(|| format!("writing {}", config_path.display()))?;
    let exe = std::env::current_exe().context("locating this executable to spawn actors")?;
    signals::install();
    let peer = Duration::from_millis(config.ipc.peer_timeout_ms);
    println!(
        "gateway {host} of run {run}: connecting to {connect}, actors {:?}, config {:016x}, dir {}",
        args.ids,
        params.fingerprint,
        dir.display()
    );
    let report = gateway::run(GatewayOptions {
        run: run.clone(),
        host: host.clone(),
        connect,
        key,
        spawn: (!args.ids.is_empty()).then(|| {
            (
                Spawner {
                    exe,
                    run: run.clone(),
                    config_path,
                    seed: 0,
                    log_dir: dir.clone(),
                },
                args.ids.clone(),
                args.actors.unwrap_or(args.ids.len()),
            )
        }),
        params,
        n_params,
        zenoh_config: args.zenoh_config.clone(),
        peer_timeout: peer,
        heartbeat: Duration::from_millis(config.ipc.heartbeat_ms),
        join_timeout: (peer * 3).max(Duration::from_secs(10)),
    })?;
    let why = match report.exit {
        GatewayExit::Shutdown => "the learner ended the run".to_string(),
        GatewayExit::LearnerGone => "the learner is gone".to_string(),
        GatewayExit::Interrupted(s) => format!("interrupted by {}", signals::name(s)),
    };
    println!(
        "gateway {host} of run {run} stopped ({why}): {} batches / {} rows relayed, {:.1} MB sent, {} network messages dropped",
        report.batches,
        report.rows,
        report.bytes_up as f64 / 1e6,
        report.frames_dropped
    );
    anyhow::ensure!(
        report.exit != GatewayExit::LearnerGone,
        "the learner of run {run} is gone"
    );
    Ok(())
}
