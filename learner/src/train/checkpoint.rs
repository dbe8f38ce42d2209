//! Checkpoints: every network, target network and Adam moment in one safetensors file with
//! PyTorch-style names (`agents.0.critic.1.weight`, shape [out, in]), and the run's state in
//! JSON (config, fingerprint, counters, the episodes it trains to, schedules). The replay is
//! not saved: a resumed run refills it (min_size_to_sample).
//!
//! The two files change together: a checkpoint is written whole into `checkpoint.new/` (files
//! and directory fsynced), then `checkpoint/` becomes `checkpoint.old/`, `checkpoint.new/`
//! becomes `checkpoint/`, the run directory is fsynced and `checkpoint.old/` removed. A crash
//! or a full disk at any point leaves a complete checkpoint: the previous one, or the new one;
//! [`recover`] (run before every read and write) settles a swap a crash interrupted.

use super::{Counters, Learner};
use crate::extensions::Extensions;
use crate::maddpg::TrainedNet;
use crate::optim::Adam;
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::path::Path;
use uavnes_shared::durable::{sync_dir, write_synced};
use uavnes_shared::nn::{Mlp, MlpShape};
use uavnes_shared::{Config, Dims};

pub const FORMAT_VERSION: u32 = 2;
pub const MODEL_FILE: &str = "checkpoint/model.safetensors";
pub const STATE_FILE: &str = "checkpoint/state.json";
const DIR: &str = "checkpoint";
const NEW_DIR: &str = "checkpoint.new";
const OLD_DIR: &str = "checkpoint.old";

/// Settles what an interrupted [`save`] left: `checkpoint/` present means it is the current
/// one (leftovers go); absent with `checkpoint.old/` present means the crash came between the
/// two renames, when `checkpoint.new/` was already complete: it becomes `checkpoint/` (or, if
/// it is gone, the old one comes back). Absent with neither: a first checkpoint that never
/// finished, removed.
pub fn recover(run_dir: &Path) -> std::io::Result<()> {
    let (dir, new, old) = (
        run_dir.join(DIR),
        run_dir.join(NEW_DIR),
        run_dir.join(OLD_DIR),
    );
    if !dir.exists() && old.exists() {
        if new.exists() {
            std::fs::rename(&new, &dir)?;
        } else {
            std::fs::rename(&old, &dir)?;
        }
        sync_dir(run_dir)?;
    }
    for leftover in [new, old] {
        if leftover.exists() {
            std::fs::remove_dir_all(&leftover)?;
        }
    }
    Ok(())
}

/// Writes the checkpoint's files into `checkpoint.new/` and swaps it in (see the module doc).
fn commit(run_dir: &Path, files: &[(&str, &[u8])]) -> std::io::Result<()> {
    let named = |e: std::io::Error, p: &Path| {
        std::io::Error::new(e.kind(), format!("writing {}: {e}", p.display()))
    };
    recover(run_dir).map_err(|e| named(e, &run_dir.join(DIR)))?;
    let (dir, new, old) = (
        run_dir.join(DIR),
        run_dir.join(NEW_DIR),
        run_dir.join(OLD_DIR),
    );
    let staged = (|| {
        std::fs::create_dir_all(&new).map_err(|e| named(e, &new))?;
        for (name, bytes) in files {
            let p = new.join(name);
            write_synced(&p, bytes).map_err(|e| named(e, &p))?;
        }
        sync_dir(&new).map_err(|e| named(e, &new))
    })();
    if let Err(e) = staged {
        let _ = std::fs::remove_dir_all(&new);
        return Err(e);
    }
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(|e| named(e, &dir))?;
    }
    std::fs::rename(&new, &dir).map_err(|e| named(e, &dir))?;
    sync_dir(run_dir).map_err(|e| named(e, run_dir))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct State {
    pub format_version: u32,
    pub config_toml: String,
    pub config_fingerprint: String,
    pub run_seed: u64,
    pub counters: Counters,
    /// The episodes the run trains to (`--episodes`, or `train.episodes`): where a resumed run
    /// stops.
    pub target_episodes: u64,
    pub adam_steps: Vec<[u64; 2]>,
    pub actor_lr: f64,
    pub critic_lr: f64,
}

/// Why a checkpoint cannot be resumed: one variant per problem, each naming the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{0} does not exist")]
    NoDir(String),
    #[error("{0} is not a run directory (no {STATE_FILE})")]
    NotARun(String),
    #[error(
        "{0} is a run of a learner other than MADDPG (lab.algo): it holds {POLICY_FILE}, not a checkpoint to evaluate or resume"
    )]
    NotMaddpg(String),
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a valid checkpoint state: {reason}")]
    State { path: String, reason: String },
    #[error("{path}: checkpoint format version {found}, this build reads {FORMAT_VERSION}")]
    Version { path: String, found: u32 },
    #[error("{path}: the stored config is refused: {reason}")]
    Config { path: String, reason: String },
    #[error("{path}: checkpoint was made with config {found}, this run has {expected}")]
    Fingerprint {
        path: String,
        found: String,
        expected: String,
    },
    #[error("{path} is not a readable safetensors file (truncated or corrupt): {reason}")]
    Model { path: String, reason: String },
    #[error("{path}: tensor {name} is missing")]
    MissingTensor { path: String, name: String },
    #[error("{path}: tensor {name} is {found}, expected F32 {expected:?}")]
    TensorShape {
        path: String,
        name: String,
        expected: Vec<usize>,
        found: String,
    },
    #[error("{path}: tensor {name} holds a non-finite value")]
    NonFinite { path: String, name: String },
    #[error("{path}: state has {found} agents, the config has {expected}")]
    AgentCount {
        path: String,
        found: usize,
        expected: usize,
    },
}

fn bytes(x: &[f32]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Safetensors entries of a network, its target and its Adam moments under `prefix.name`.
fn trained_tensors(
    prefix: &str,
    name: &str,
    t: &TrainedNet,
    out: &mut Vec<(String, Vec<usize>, Vec<u8>)>,
) {
    net_tensors(&format!("{prefix}.{name}"), &t.net, out);
    net_tensors(&format!("{prefix}.{name}_target"), &t.target, out);
    let (m, v) = t.opt.moments();
    out.push((
        format!("{prefix}.{name}_adam.exp_avg"),
        vec![m.len()],
        bytes(m),
    ));
    out.push((
        format!("{prefix}.{name}_adam.exp_avg_sq"),
        vec![v.len()],
        bytes(v),
    ));
}

fn net_tensors(prefix: &str, net: &Mlp, out: &mut Vec<(String, Vec<usize>, Vec<u8>)>) {
    let sizes = &net.shape().sizes;
    for l in 0..sizes.len() - 1 {
        let (w, b) = net.layer(l);
        out.push((
            format!("{prefix}.{l}.weight"),
            vec![sizes[l + 1], sizes[l]],
            bytes(w),
        ));
        out.push((format!("{prefix}.{l}.bias"), vec![sizes[l + 1]], bytes(b)));
    }
}

/// What a learner other than MADDPG leaves in its run directory ([`save_networks`]).
pub const POLICY_FILE: &str = "policy.safetensors";

/// Safetensors bytes of (name, shape, little-endian f32 bytes) entries.
fn serialize(tensors: &[(String, Vec<usize>, Vec<u8>)]) -> std::io::Result<Vec<u8>> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b).expect("sizes match"),
            )
        })
        .collect();
    safetensors::serialize(views, None).map_err(std::io::Error::other)
}

/// A trained policy's networks alone, as `<name>.<layer>.weight` / `.bias` (PyTorch's
/// `nn.Linear` layout, out × in), written to `path` durably: what a learner other than MADDPG
/// leaves in its run directory.
pub fn save_networks(path: &Path, nets: &[(&str, &Mlp)]) -> std::io::Result<()> {
    let mut tensors = Vec::new();
    for (name, net) in nets {
        net_tensors(name, net, &mut tensors);
    }
    write_synced(path, &serialize(&tensors)?)
}

pub fn save(run_dir: &Path, learner: &Learner) -> std::io::Result<()> {
    let m = &learner.maddpg;
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (i, (a, c)) in m.actors.iter().zip(&m.critics).enumerate() {
        trained_tensors(&format!("agents.{i}"), "actor", a, &mut tensors);
        trained_tensors(&format!("agents.{i}"), "critic", c, &mut tensors);
    }
    let blob = serialize(&tensors)?;
    let state = State {
        format_version: FORMAT_VERSION,
        config_toml: learner.config.to_toml(),
        config_fingerprint: format!("{:016x}", learner.config.fingerprint()),
        run_seed: learner.run_seed,
        counters: learner.counters,
        target_episodes: learner.target_episodes,
        adam_steps: m
            .actors
            .iter()
            .zip(&m.critics)
            .map(|(a, c)| [a.opt.step_count(), c.opt.step_count()])
            .collect(),
        actor_lr: f64::from(m.actors[0].opt.lr()),
        critic_lr: f64::from(m.critics[0].opt.lr()),
    };
    let state = serde_json::to_string_pretty(&state)?;
    commit(
        run_dir,
        &[
            ("model.safetensors", &blob),
            ("state.json", state.as_bytes()),
        ],
    )
}

/// Reads a run's state (config, counters) without the tensors.
pub fn read_state(run_dir: &Path) -> Result<State, CheckpointError> {
    if !run_dir.is_dir() {
        return Err(CheckpointError::NoDir(run_dir.display().to_string()));
    }
    // A swap a crash interrupted is settled first (best effort: a read-only run still reads).
    if !run_dir.join(DIR).exists() {
        let _ = recover(run_dir);
    }
    let path = run_dir.join(STATE_FILE);
    if !path.exists() {
        let dir = run_dir.display().to_string();
        if run_dir.join(POLICY_FILE).exists() {
            return Err(CheckpointError::NotMaddpg(dir));
        }
        return Err(CheckpointError::NotARun(dir));
    }
    let p = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
        path: p.clone(),
        source,
    })?;
    // The version first, so a state of another format says so rather than "missing field".
    let version = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format_version")?.as_u64());
    if let Some(found) = version
        && found != u64::from(FORMAT_VERSION)
    {
        return Err(CheckpointError::Version {
            path: p,
            found: u32::try_from(found).unwrap_or(u32::MAX),
        });
    }
    serde_json::from_str(&text).map_err(|e| CheckpointError::State {
        path: p,
        reason: e.to_string(),
    })
}

/// The state and the config it stores, built (validated, with `ext`'s options) and checked
/// against its fingerprint: what `train --resume` runs with.
pub fn read_run(run_dir: &Path, ext: &Extensions) -> Result<(State, Config), CheckpointError> {
    let state = read_state(run_dir)?;
    let path = run_dir.join(STATE_FILE).display().to_string();
    let config = ext
        .config_builder()
        .text(&path, &state.config_toml)
        .build()
        .map_err(|e| CheckpointError::Config {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    let expected = format!("{:016x}", config.fingerprint());
    if state.config_fingerprint != expected {
        return Err(CheckpointError::Fingerprint {
            path,
            found: state.config_fingerprint,
            expected,
        });
    }
    Ok((state, config))
}

/// The trained actors of a checkpoint, without the critics, optimisers or a replay: what
/// evaluation needs.
#[derive(Debug, Clone)]
pub struct TrainedActors {
    /// The run's config (from state.json); its dims and hidden sizes shape the actors.
    pub config: Config,
    pub run_seed: u64,
    pub dims: Dims,
    pub shape: MlpShape,
    /// Every actor network's parameters, agent after agent (as the learner publishes them).
    pub params: Vec<f32>,
    pub weights_version: u64,
    pub episodes: u64,
}

/// Reads the actor networks of `run_dir`'s checkpoint; a missing, truncated or corrupt file
/// is an error naming it.
pub fn load_actors(run_dir: &Path, ext: &Extensions) -> Result<TrainedActors, CheckpointError> {
    let (state, config) = read_run(run_dir, ext)?;
    let dims = ext.spec(&config).layout.dims;
    let shape = crate::maddpg::actor_shape(&config, dims.obs);
    let (p, blob) = read_model(run_dir)?;
    let st = parse_model(&blob, &p)?;
    let mut params = Vec::with_capacity(shape.n_params() * dims.n_uavs);
    for i in 0..dims.n_uavs {
        params.extend(read_net(
            &st,
            &format!("agents.{i}.actor"),
            &shape.sizes,
            &p,
        )?);
    }
    Ok(TrainedActors {
        config,
        run_seed: state.run_seed,
        dims,
        shape,
        params,
        weights_version: state.counters.weights_version,
        episodes: state.counters.episodes,
    })
}

/// The model file's path (for errors) and bytes.
fn read_model(run_dir: &Path) -> Result<(String, Vec<u8>), CheckpointError> {
    let path = run_dir.join(MODEL_FILE);
    let p = path.display().to_string();
    let blob = std::fs::read(&path).map_err(|source| CheckpointError::Io {
        path: p.clone(),
        source,
    })?;
    Ok((p, blob))
}

fn parse_model<'a>(blob: &'a [u8], path: &str) -> Result<SafeTensors<'a>, CheckpointError> {
    SafeTensors::deserialize(blob).map_err(|e| CheckpointError::Model {
        path: path.to_string(),
        reason: e.to_string(),
    })
}

/// Reads what [`trained_tensors`] wrote into `t`, its optimiser at `steps` steps.
fn load_trained(
    st: &SafeTensors<'_>,
    prefix: &str,
    name: &str,
    t: &mut TrainedNet,
    steps: u64,
    lr: f64,
    path: &str,
) -> Result<(), CheckpointError> {
    load_net(st, &format!("{prefix}.{name}"), &mut t.net, path)?;
    load_net(st, &format!("{prefix}.{name}_target"), &mut t.target, path)?;
    let n = t.net.n_params();
    let m = read_f32(st, &format!("{prefix}.{name}_adam.exp_avg"), &[n], path)?;
    let v = read_f32(st, &format!("{prefix}.{name}_adam.exp_avg_sq"), &[n], path)?;
    t.opt = Adam::from_state(lr as f32, steps, m, v);
    Ok(())
}

fn load_net(
    st: &SafeTensors<'_>,
    prefix: &str,
    net: &mut Mlp,
    path: &str,
) -> Result<(), CheckpointError> {
    let flat = read_net(st, prefix, &net.shape().sizes.clone(), path)?;
    net.params_mut().copy_from_slice(&flat);
    Ok(())
}

/// One network's flat parameters (layer after layer, weight then bias), each tensor checked
/// for its name, shape, dtype and finiteness.
fn read_net(
    st: &SafeTensors<'_>,
    prefix: &str,
    sizes: &[usize],
    path: &str,
) -> Result<Vec<f32>, CheckpointError> {
    let mut flat = Vec::new();
    for l in 0..sizes.len() - 1 {
        for (suffix, shape) in [
            ("weight", vec![sizes[l + 1], sizes[l]]),
            ("bias", vec![sizes[l + 1]]),
        ] {
            let name = format!("{prefix}.{l}.{suffix}");
            flat.extend(read_f32(st, &name, &shape, path)?);
        }
    }
    Ok(flat)
}

fn read_f32(
    st: &SafeTensors<'_>,
    name: &str,
    shape: &[usize],
    path: &str,
) -> Result<Vec<f32>, CheckpointError> {
    let t = st
        .tensor(name)
        .map_err(|_| CheckpointError::MissingTensor {
            path: path.to_string(),
            name: name.to_string(),
        })?;
    if t.dtype() != Dtype::F32
        || t.shape() != shape
        || t.data().len() != 4 * shape.iter().product::<usize>()
    {
        return Err(CheckpointError::TensorShape {
            path: path.to_string(),
            name: name.to_string(),
            expected: shape.to_vec(),
            found: format!("{:?} {:?}", t.dtype(), t.shape()),
        });
    }
    let values: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if !values.iter().all(|v| v.is_finite()) {
        return Err(CheckpointError::NonFinite {
            path: path.to_string(),
            name: name.to_string(),
        });
    }
    Ok(values)
}

/// Loads the tensors and counters of `run_dir` into `learner` (same config fingerprint).
pub fn load(run_dir: &Path, learner: &mut Learner) -> Result<(), CheckpointError> {
    let state = read_state(run_dir)?;
    let expected = format!("{:016x}", learner.config.fingerprint());
    if state.config_fingerprint != expected {
        return Err(CheckpointError::Fingerprint {
            path: run_dir.join(STATE_FILE).display().to_string(),
            found: state.config_fingerprint,
            expected,
        });
    }
    let (p, blob) = read_model(run_dir)?;
    let st = parse_model(&blob, &p)?;
    let m = &mut learner.maddpg;
    if state.adam_steps.len() != m.n_agents() {
        return Err(CheckpointError::AgentCount {
            path: run_dir.join(STATE_FILE).display().to_string(),
            found: state.adam_steps.len(),
            expected: m.n_agents(),
        });
    }
    for (i, (a, c)) in m.actors.iter_mut().zip(&mut m.critics).enumerate() {
        let prefix = format!("agents.{i}");
        let [actor_steps, critic_steps] = state.adam_steps[i];
        load_trained(&st, &prefix, "actor", a, actor_steps, state.actor_lr, &p)?;
        load_trained(&st, &prefix, "critic", c, critic_steps, state.critic_lr, &p)?;
    }
    learner.counters = state.counters;
    learner.target_episodes = state.target_episodes;
    learner.maddpg.updates = state.counters.updates;
    Ok(())
}
