//! The scenario and the training setup as one validated, fingerprinted value.
//!
//! The numbers live once, in `default.toml` (compiled in); these structs only name them, with the
//! unit in the field name. A user's file and `--set key=value` overrides are merged over the
//! defaults as TOML trees, then deserialised with unknown keys refused, then validated
//! (`validate.rs`): every bad field is its own error.

mod load;
mod validate;

pub use load::{ConfigBuilder, DEFAULT_TOML, PRESETS};
pub use validate::{FieldError, MAX_UAVS};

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
    /// Nearest unserved cells appended to o_i (0: the paper's o_i exactly).
    #[serde(default)]
    pub clusters: u32,
    /// d₀ of the offset encoding Δ/(‖Δ‖ + d₀) of observed users and cells (m); 0: the paper's
    /// Δ / half-width.
    #[serde(default)]
    pub offset_scale_m: f64,
    /// Append to o_i the target of the unserved cell no partner is nearer to (envsim's
    /// `claim` module); false: the paper's o_i.
    #[serde(default, skip_serializing_if = "is_default")]
    pub claim: bool,
    /// Append to o_i the velocity of the expected-coverage climb (envsim's `climb` module), a
    /// rule of o_i that needs the claim; false: the paper's o_i.
    #[serde(default, skip_serializing_if = "is_default")]
    pub climb: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reward {
    /// ω1.
    pub w_coverage: f64,
    /// ω2.
    pub w_energy: f64,
    /// Whose coverage an agent is trained on (evaluation always reports eq. 19).
    #[serde(default)]
    pub coverage: RewardCoverage,
    /// β of potential-based shaping (envsim's `shaping`): the critics learn
    /// r_i + γΦ_i(s') − Φ_i(s) with Φ_i = β ω1 ĉ_i / (1 − γ), ĉ_i the coverage UAV i's position
    /// and power promise under the mean channel. 0: eq. 19 as the paper trains on it.
    #[serde(default, skip_serializing_if = "is_default")]
    pub shaping: f64,
    /// τ of ĉ_i: a user counts σ(ln(R̄/R_req)/τ), R̄ its mean-channel rate and R_req its traffic
    /// class's mean demand (the smaller τ, the closer to the hard QoS test of eq. 12).
    #[serde(
        default = "default_shaping_margin",
        skip_serializing_if = "is_default_shaping_margin"
    )]
    pub shaping_margin: f64,
}

/// The coverage term of the reward the critics learn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardCoverage {
    /// C_i(t), the users UAV i serves: eq. 19 as the paper writes it.
    #[default]
    Own,
    /// C(t) = Σ_i C_i(t), the fleet's coverage (the objective of P1) with the agent's own
    /// energy term: leaving a cluster a partner also covers costs the leaver nothing.
    Team,
    /// C(t) − C_{−i}(t), the fleet's coverage less what it would be with UAV i silent: agent
    /// i's own contribution to P1's objective (a difference reward, Wolpert & Tumer 2002). Its
    /// action moves it exactly as it moves C(t), while the partners' own luck cancels out; a
    /// UAV that takes users a partner would serve anyway earns nothing for them.
    Difference,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baselines {
    pub knn_restarts: u32,
    pub knn_power_fraction: f64,
    pub greedy_headings: u32,
    pub greedy_power_levels: Vec<f64>,
    /// What QoS-Aware Greedy knows of the channel of the step it acts in.
    #[serde(default, skip_serializing_if = "is_default")]
    pub greedy_channel: GreedyChannel,
}

/// The channel QoS-Aware Greedy searches on. SCENARIO.md draws step t's fading before its
/// actions and lets Greedy search on it; the other two are causal: a UAV that moves 20 m cannot
/// know the small-scale fading it will find there (docs/experiments.md, session 10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GreedyChannel {
    /// Step t's own fading, GBS interference and demands (SCENARIO.md's Greedy).
    #[default]
    Current,
    /// Step t's GBS interference and demands, the UAV links' fading at its mean |h̃|² = 1.
    MeanFading,
    /// Step t − 1's links: fading, interference and demands as last measured (on the
    /// episode's first step, which has none, `MeanFading`).
    Last,
}

/// Where actor i's update takes the other agents' actions a_j (j ≠ i) from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartnerActions {
    /// The replayed a_j, as MADDPG (Lowe et al. 2017) does.
    Replay,
    /// The partners' current policies μ_j(o_j): the centralised policy gradient of FACMAC
    /// (Peng et al. 2021), which evaluates i's change against what the others do now.
    Current,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorityReduce {
    /// max_i |δ_i| + ε over the N critics.
    Max,
    /// mean_i |δ_i| + ε.
    Mean,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    Constant,
    /// lr · factor from `at_episode` on (the paper: 5 000 of 25 000).
    StepDecay {
        at_episode: u64,
        factor: f64,
    },
    /// Cosine from lr down to lr · min_factor over `episodes`.
    Cosine {
        episodes: u64,
        min_factor: f64,
    },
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
    /// λ of the actor penalty λ·mean‖a_i‖² on the tanh outputs, which keeps them off
    /// saturation (Andrychowicz et al. 2017 use it for DDPG); 0 is the paper's loss.
    pub action_l2: f64,
    /// One actor network μ for every UAV instead of one each (parameter sharing, Terry et al.
    /// 2020): the UAVs are alike and o_i is agent-relative, so μ learns from N× the data.
    pub share_actor: bool,
    pub partner_actions: PartnerActions,
    /// λ_T of the actor's λ_T·mean‖μ_i(o_i) − T(o_i)‖² towards the claim teacher T
    /// (envsim's `claim::ClaimTeacher`, a rule of o_i alone; needs `observation.claim`), on the
    /// rows where the critic rates T's action above μ_i's (the Q-filter of Nair et al. 2018).
    /// 0: the paper's loss.
    #[serde(default, skip_serializing_if = "is_default")]
    pub teacher_weight: f64,
    /// λ_T falls linearly to 0 at this update; 0: λ_T stays.
    #[serde(default, skip_serializing_if = "is_default")]
    pub teacher_until_update: u64,
    /// σ̃ of TD3's target policy smoothing (Fujimoto et al. 2018): the target actions a'_j get
    /// clip(N(0, σ̃²), −c, c) before the critics' targets read them; 0: MADDPG's plain a'_j.
    #[serde(default, skip_serializing_if = "is_default")]
    pub target_noise: f64,
    /// c of that clip.
    #[serde(
        default = "default_target_noise_clip",
        skip_serializing_if = "is_default_target_noise_clip"
    )]
    pub target_noise_clip: f64,
    /// d of TD3's delayed policy updates: the actors and every target network step on every
    /// d-th update, the critics on each; 1: MADDPG.
    #[serde(
        default = "default_policy_delay",
        skip_serializing_if = "is_default_policy_delay"
    )]
    pub policy_delay: u32,
    /// TD3's clipped double Q: a second critic Q_i² per agent, trained on the same target
    /// y_i = r_i + γ·min(Q'_i¹, Q'_i²); the actor ascends Q_i¹. false: MADDPG's one critic.
    #[serde(default, skip_serializing_if = "is_default")]
    pub twin_critics: bool,
    /// α of advantage learning (Baird 1999; Bellemare et al. 2016, "Increasing the action
    /// gap"): y_i = r_i + γ Q'_i(x', a') − α (Q'_i(x, a_i ← μ'_i(o_i)) − Q'_i(x, a)). The fixed
    /// point lowers every action by α times its gap to the target policy's, so Q_i separates
    /// actions more while the noise of r and Q'(x') stays as it was. 0: MADDPG's target.
    #[serde(default, skip_serializing_if = "is_default")]
    pub advantage_learning: f64,
    /// k: each decision a_i = μ_i(o_i) (plus its exploration noise) is held for k env steps
    /// (action repeat, Mnih et al. 2015; a macro-action of one decision): one replay row per
    /// decision, carrying r = Σ_{j<k} γ^j r_{t+j} and o_{t+k}, and the targets bootstrap with
    /// γ^k. A decision then moves the return k times as much as one step's does. 1: the paper's
    /// one decision per step.
    #[serde(
        default = "default_action_repeat",
        skip_serializing_if = "is_default_action_repeat"
    )]
    pub action_repeat: u32,
    /// n: n-step returns (Sutton 1988; Ape-X DDPG and D4PG use n = 5). A replay row carries
    /// decision t's o_t and a_t, R = Σ_{m<n} γ^{km} r_{t+m} over the next n decisions (each
    /// decision's own r as above) and o_{t+n}, and its target bootstraps with γ^{kn}. Near the
    /// episode's end the window stops at T: fewer decisions, and a discount to match (the
    /// row's `discount` column). The intermediate decisions are the behaviour policy's, as in
    /// Ape-X. 1: the paper's one-step targets.
    #[serde(default = "default_n_step", skip_serializing_if = "is_default_n_step")]
    pub n_step: u32,
    /// Critics read the joint observation as the joint action leaves it (envsim's
    /// `afterstate`): each UAV's position moved by v_i Δt, its offsets to what it observes
    /// shifted back, its power the new one; the actions stay in the input too. Needs joint
    /// observations and linear offsets, and no reward shaping (its −Φ(s) reads the positions
    /// before the move). false: MADDPG's (o, a).
    #[serde(default, skip_serializing_if = "is_default")]
    pub critic_afterstate: bool,
    /// Layer normalisation (no gain, no bias) between each hidden layer of the critics and its
    /// ReLU (`shared::nn::Norm::Layer`). No parameter is added, so checkpoints keep their
    /// tensors. false: the paper's plain MLP.
    #[serde(default, skip_serializing_if = "is_default")]
    pub critic_layer_norm: bool,
    pub priority: PriorityReduce,
    pub updates_per_publish: u32,
    pub lr_schedule: LrSchedule,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    Prioritized,
    Uniform,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Replay {
    pub capacity: u32,
    pub sampling: Sampling,
    /// α.
    pub alpha: f64,
    /// β at the first update.
    pub beta_start: f64,
    /// β at the last update.
    pub beta_end: f64,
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
    #[error("config file {path} is not valid TOML: {message}")]
    Syntax { path: String, message: String },
    #[error("bad override `{given}`: {reason}")]
    Override { given: String, reason: String },
    #[error("unknown preset `{given}` (known: {known})")]
    Preset { given: String, known: String },
    #[error("{origin}: unknown key `{key}`")]
    UnknownKey { origin: String, key: String },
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

// Options added after a release stay out of the canonical TOML while they hold their
// default, so the fingerprint of every earlier config, and with it every earlier checkpoint and
// peer, stays valid (`shared/tests/config.rs`, `options_at_their_defaults_keep_the_fingerprint`).

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

fn default_target_noise_clip() -> f64 {
    0.5
}

fn is_default_target_noise_clip(v: &f64) -> bool {
    *v == default_target_noise_clip()
}

fn default_policy_delay() -> u32 {
    1
}

fn is_default_policy_delay(v: &u32) -> bool {
    *v == default_policy_delay()
}

fn default_true() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

fn default_shaping_margin() -> f64 {
    0.5
}

fn is_default_shaping_margin(v: &f64) -> bool {
    *v == default_shaping_margin()
}

fn default_n_step() -> u32 {
    1
}

fn is_default_n_step(v: &u32) -> bool {
    *v == default_n_step()
}

fn default_action_repeat() -> u32 {
    1
}

fn is_default_action_repeat(v: &u32) -> bool {
    *v == default_action_repeat()
}
