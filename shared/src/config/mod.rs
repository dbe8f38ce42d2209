//! The scenario and the training setup as one validated, fingerprinted value.
//!
//! The numbers live once, in `default.toml` (compiled in); these structs only name them, with the
//! unit in the field name. A user's file and `--set key=value` overrides are merged over the
//! defaults as TOML trees, then deserialised with unknown keys refused, then validated
//! (`validate.rs`): every bad field is its own error.

mod load;
mod validate;

pub use load::{
    ConfigBuilder, ConfigExtension, DEFAULT_TOML, LAB_TABLE, MAX_CONFIG_BYTES, PRESETS,
};
pub use validate::{FieldError, MAX_ACTORS, MAX_UAVS, Problem};

use serde::{Deserialize, Serialize};

/// Everything a run depends on. Actor and learner processes must hold the same one
/// (compared by [`Config::fingerprint`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub episode: Episode,
    pub layout: Layout,
    pub antenna: Antenna,
    pub users: Users,
    pub traffic: Traffic,
    pub cells: Cells,
    pub uav: Uav,
    pub channel: Channel,
    pub gbs_power: GbsPower,
    pub observation: Observation,
    pub reward: Reward,
    pub baselines: Baselines,
    pub maddpg: Maddpg,
    pub noise: Noise,
    pub replay: Replay,
    pub rate_limiter: RateLimiter,
    pub train: Train,
    pub ipc: Ipc,
    /// The lab's options (`[lab]`, read by the lab crate; a binary without the lab refuses
    /// them). Absent while every lab option holds its default, so the product's fingerprint
    /// does not depend on whether the lab is built in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lab: Option<toml::Table>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    /// Δt, seconds per step.
    pub dt_s: f64,
    /// T, steps per episode.
    pub steps: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    pub isd_m: f64,
    /// Hexagonal rings of sites around the centre one: 1 → 7 sites, 2 → 19.
    pub rings: u32,
    /// One boresight per sector, degrees counter-clockwise from east.
    pub boresights_deg: Vec<f64>,
    pub bs_height_m: f64,
    pub user_height_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Antenna {
    pub peak_gain_dbi: f64,
    pub h3db_deg: f64,
    pub v3db_deg: f64,
    pub tilt_deg: f64,
    pub max_attenuation_db: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Users {
    /// M, users per episode.
    pub count: u32,
    pub hotspot_fraction: f64,
    pub hotspots: u32,
    pub hotspot_sigma_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Traffic {
    pub surge_probability: f64,
    pub surge_factor_min: f64,
    pub surge_factor_max: f64,
    pub surge_steps_min: u32,
    pub surge_steps_max: u32,
    pub demand_cap_mbps: f64,
    pub classes: Vec<TrafficClass>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrafficClass {
    pub name: String,
    /// Fraction of users running this application; the shares sum to 1.
    pub share: f64,
    /// Long-run mean demand, Mbit/s (surges excluded).
    pub mean_mbps: f64,
    pub kind: TrafficKind,
    /// `log_normal`: σ of ln(demand).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_sigma: Option<f64>,
    /// `on_off`: demand while ON, Mbit/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_mbps: Option<f64>,
    /// `on_off`: demand while OFF (background traffic), Mbit/s; 0 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_mbps: Option<f64>,
    /// `on_off`: mean ON duration, steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_on_steps: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrafficKind {
    /// demand = mean · exp(σZ − σ²/2), Z ~ N(0, 1) every step: mean preserved.
    LogNormal,
    /// Two-state chain: `on_mbps` while ON, `off_mbps` while OFF; ON lasts `mean_on_steps` on
    /// average and the OFF duration is set so that the stationary mean is `mean_mbps`.
    OnOff,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellMode {
    /// Cells sleep by forecast demand, fail and are woken as SCENARIO.md describes.
    EnergySaving,
    /// No cell ever sleeps or fails: the All-Cell-ON energy reference.
    AllOn,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cells {
    pub mode: CellMode,
    /// γ_th, Mbit/s.
    pub sleep_threshold_mbps: f64,
    pub outage_probability: f64,
    pub wake_demand_factor: f64,
    pub wake_after_steps: u32,
    /// T_react, steps.
    pub reactivation_steps: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Propulsion {
    /// E_prop = α1‖v‖² + α2‖v‖ (paper eq. 14).
    Quadratic,
    /// Zeng, Xu and Zhang (IEEE TWC 2019) rotary-wing power, hover 168.5 W.
    RotaryWing,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Uav {
    /// N.
    pub count: u32,
    /// H.
    pub altitude_m: f64,
    pub v_max_mps: f64,
    pub p_max_w: f64,
    pub sum_power_fraction: f64,
    pub start_power_fraction: f64,
    pub propulsion: Propulsion,
    /// α1, W·s²/m².
    pub alpha1: f64,
    /// α2, W·s/m.
    pub alpha2: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    pub carrier_hz: f64,
    pub pathloss_exponent: f64,
    pub a2g_excess_loss: bool,
    pub los_a: f64,
    pub los_b: f64,
    pub eta_los_db: f64,
    pub eta_nlos_db: f64,
    pub rician_k_db: f64,
    pub gbs_pathloss_intercept_db: f64,
    pub gbs_pathloss_slope_db: f64,
    pub gbs_min_distance_m: f64,
    pub shadowing_sigma_db: f64,
    pub gbs_power_dbm: f64,
    pub bandwidth_hz: f64,
    pub noise_psd_dbm_hz: f64,
    pub noise_figure_db: f64,
    pub cell_capacity_mbps: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GbsPower {
    pub n_trx: u32,
    pub p0_w: f64,
    pub delta_p: f64,
    pub p_out_max_w: f64,
    pub p_sleep_w: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    pub nearest_users: u32,
    pub radius_m: f64,
    pub demand_scale_mbps: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reward {
    /// ω1.
    pub w_coverage: f64,
    /// ω2.
    pub w_energy: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baselines {
    pub knn_restarts: u32,
    pub knn_power_fraction: f64,
    pub greedy_headings: u32,
    pub greedy_power_levels: Vec<f64>,
}

/// What a centralised critic sees besides the joint action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticInput {
    /// s: every user, every cell, every UAV (SCENARIO.md's global state).
    GlobalState,
    /// o_1..o_N concatenated ("critic receives concatenated joint observations", sec. IV-B).
    JointObservations,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Maddpg {
    pub critic_input: CriticInput,
    /// γ.
    pub gamma: f64,
    /// τ.
    pub tau: f64,
    pub actor_hidden: Vec<u32>,
    pub critic_hidden: Vec<u32>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub batch_size: u32,
    pub actor_grad_clip: f64,
    pub critic_grad_clip: f64,
    /// n: n-step returns (Sutton 1988; Ape-X DDPG and D4PG use n = 5). A replay row carries
    /// step t's o_t and a_t, R = Σ_{m<n} γ^m r_{t+m} and o_{t+n}, and its target bootstraps
    /// with γ^n. Near the episode's end the window stops at T: fewer steps, and a discount to
    /// match (the row's `discount` column). The intermediate actions are the behaviour
    /// policy's, as in Ape-X. 1: the paper's one-step targets.
    #[serde(default = "default_n_step", skip_serializing_if = "is_default_n_step")]
    pub n_step: u32,
    pub updates_per_publish: u32,
    /// The episode from which both learning rates are multiplied by `lr_decay_factor` (the
    /// paper halves them at 5 000 of its 25 000 episodes).
    pub lr_decay_episode: u64,
    pub lr_decay_factor: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// θ.
    pub theta: f64,
    /// μ.
    pub mu: f64,
    /// σ at the first step.
    pub sigma: f64,
    pub sigma_decay: f64,
    pub sigma_min: f64,
    pub off_after_episode: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Replay {
    pub capacity: u32,
    /// α.
    pub alpha: f64,
    /// β at the first episode.
    pub beta_start: f64,
    /// β at `beta_episodes` episodes and after.
    pub beta_end: f64,
    /// Episodes over which β rises linearly from `beta_start` to `beta_end`: the paper's
    /// budget, whatever a run's own length (a 1 000-episode run ends at β = 0.424).
    pub beta_episodes: u64,
    /// ε.
    pub epsilon: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnFull {
    /// Actors wait (backpressure) until the learner has sampled enough.
    Block,
    /// Rows beyond the limit are dropped and counted.
    Drop,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateLimiter {
    pub min_size_to_sample: u32,
    pub samples_per_insert: f64,
    pub error_buffer: f64,
    pub on_full: OnFull,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Train {
    pub episodes: u64,
    pub envs_per_actor: u32,
    pub checkpoint_every_episodes: u64,
    pub eval_episodes: u32,
    /// Non-finite updates (loss, priority or parameters) refused before the run stops with an
    /// error: a few are a bad batch, many are a diverged run.
    pub max_nonfinite: u64,
    /// Rounds of one batch per actor per weights version (docs/architecture.md, "Lockstep"):
    /// every actor makes one batch with weights version v and waits for v + 1; the learner takes
    /// the round's batches in actor-id order, makes the updates the rate limiter allows and
    /// publishes v + 1. The same seed and actor count then give the same run, bit for bit, in
    /// process or over shared memory. false: free-running actors and learner (the most
    /// throughput; the interleaving, so the result, varies from run to run).
    #[serde(default = "default_true", skip_serializing_if = "is_true")]
    pub lockstep: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ipc {
    pub batch_rows: u32,
    pub subscriber_buffer: u32,
    pub max_actors: u32,
    pub heartbeat_ms: u64,
    pub peer_timeout_ms: u64,
    /// Restarts of a spawned actor that died, per actor id (0: never restart).
    pub max_respawns: u32,
}

impl Config {
    /// The embedded default scenario (validated: a broken default is a build bug, caught by tests).
    pub fn default_scenario() -> Config {
        ConfigBuilder::new()
            .build()
            .expect("the embedded default.toml is valid")
    }

    /// The effective configuration as canonical TOML (field order of the structs).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// A stable 64-bit fingerprint: FNV-1a of the canonical TOML. Equal configs give equal
    /// fingerprints on every machine and build; it goes on the wire and into checkpoints.
    pub fn fingerprint(&self) -> u64 {
        fnv1a64(self.to_toml().as_bytes())
    }
}

/// FNV-1a, 64 bit: tiny, stable across platforms and Rust versions (unlike `DefaultHasher`).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path} is not a regular file")]
    NotAFile { path: String },
    #[error("config file {path} is {bytes} bytes, more than the 1 MiB a config may be")]
    TooLarge { path: String, bytes: u64 },
    #[error("config file {path} is not valid TOML: {message}")]
    Syntax { path: String, message: String },
    #[error("bad override `{given}`: {reason}")]
    Override { given: String, reason: String },
    #[error("unknown preset `{given}` (known: {known})")]
    Preset { given: String, known: String },
    #[error("{origin}: unknown key `{key}`")]
    UnknownKey { origin: String, key: String },
    #[error(
        "{origin}: the [lab] options need a uavnes built with the lab (cargo run --release -p uavnes --features lab -- …)"
    )]
    NoLab { origin: String },
    #[error("{origin}: `{key}` must be {expected}, got {found}")]
    WrongType {
        origin: String,
        key: String,
        expected: &'static str,
        found: &'static str,
    },
    #[error("{origin} does not match the schema: {message}")]
    Schema { origin: String, message: String },
    #[error("invalid config: {}", join_errors(.0))]
    Invalid(Vec<FieldError>),
}

fn join_errors(errors: &[FieldError]) -> String {
    errors
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

// An option added after a release stays out of the canonical TOML while it holds its default,
// so the fingerprint of every earlier config, and with it every earlier checkpoint and peer,
// stays valid (`shared/tests/config.rs`).

fn default_true() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

fn default_n_step() -> u32 {
    1
}

fn is_default_n_step(v: &u32) -> bool {
    *v == default_n_step()
}
