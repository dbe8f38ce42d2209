//! The lab's options: the `[lab]` table of the config, its defaults, its presets and its checks.

use serde::Deserialize;
use uavnes_shared::Config;
use uavnes_shared::config::{ConfigExtension, CriticInput, FieldError, LAB_TABLE, Problem};

/// Every lab option, each with its default in `defaults.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabConfig {
    /// o_i ends with the claimed cell's target ([`crate::claim::ClaimPart`]).
    pub claim: bool,
    /// ... and then with the expected-coverage climb's velocity ([`crate::climb::ClimbPart`]).
    pub climb: bool,
    /// d₀ of the offset code Δ/(‖Δ‖ + d₀) of observed users and the claim (m); 0: the paper's
    /// Δ / half-width.
    pub offset_scale_m: f64,
    /// λ_T of the teacher term ([`crate::teacher::TeacherTerm`]); 0: the paper's actor loss.
    pub teacher_weight: f64,
    /// β of potential-based shaping ([`crate::shaping::Shaping`]); 0: eq. 27 as the paper
    /// trains on it.
    pub shaping: f64,
    /// τ of the shaping potential's soft QoS test.
    pub shaping_margin: f64,
    /// Critics read the afterstate ([`crate::afterstate::Afterstate`]).
    pub critic_afterstate: bool,
    /// The learner: `maddpg` (the core's), `option_dqn` ([`crate::option_dqn`]),
    /// `option_vdn` ([`crate::option_vdn`]) or `option_mappo` ([`crate::option_mappo`]).
    pub algo: String,
    pub option_dqn: OptionDqnConfig,
    pub option_vdn: OptionVdnConfig,
    pub option_mappo: OptionMappoConfig,
}

/// The hyperparameters of [`crate::option_mappo`] beyond the option settings of
/// `[lab.option_dqn]` it shares (targets, controller, mask, environments, gradient clip).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptionMappoConfig {
    pub gamma: f64,
    pub gae_lambda: f64,
    pub lr: f64,
    pub hidden: Vec<usize>,
    pub epochs: usize,
    pub minibatches: usize,
    pub clip: f64,
    pub entropy: f64,
}

/// What [`crate::option_vdn`] adds to `[lab.option_dqn]`, whose settings it shares.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptionVdnConfig {
    pub decision_steps: u32,
}

/// The hyperparameters of [`crate::option_dqn`], each with its symbol and meaning in
/// `defaults.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptionDqnConfig {
    pub gamma: f64,
    pub hidden: Vec<usize>,
    pub lr: f64,
    pub batch_size: usize,
    pub buffer: usize,
    pub learning_starts: usize,
    pub updates_per_decision: f64,
    pub tau: f64,
    pub eps_start: f64,
    pub eps_end: f64,
    pub eps_fraction: f64,
    pub max_option_steps: u32,
    pub stay_steps: u32,
    pub power_fraction: f64,
    pub envs: usize,
    pub grad_clip: f64,
    pub mask_active_cells: bool,
}

/// The learners `lab.algo` names.
pub const ALGOS: [&str; 4] = ["maddpg", "option_dqn", "option_vdn", "option_mappo"];

/// `defaults.toml`: the lab's table with every option at its default.
pub const DEFAULTS: &str = include_str!("defaults.toml");

/// The lab's presets, merged over the defaults before `--config` / `--set`.
pub const PRESETS: &[(&str, &str)] = &[
    ("teacher", include_str!("presets/teacher.toml")),
    ("climb", include_str!("presets/climb.toml")),
];

/// What the lab adds to the configuration.
pub static CONFIG: ConfigExtension = ConfigExtension {
    table: LAB_TABLE,
    defaults: DEFAULTS,
    presets: PRESETS,
    validate,
};

impl LabConfig {
    /// The lab's options of `c`: its `[lab]` table, or every default when it has none.
    pub fn of(c: &Config) -> LabConfig {
        let table = match &c.lab {
            Some(t) => toml::Value::Table(t.clone()),
            None => {
                let defaults: toml::Table = DEFAULTS.parse().expect("the lab's defaults parse");
                defaults[LAB_TABLE].clone()
            }
        };
        // The config builder checked the table against the defaults' keys and types.
        table
            .try_into()
            .expect("a built config's [lab] table deserialises")
    }
}

/// Every violated constraint of the lab's options, in field order.
pub fn validate(c: &Config) -> Vec<FieldError> {
    let lab = LabConfig::of(c);
    let mut errors = Vec::new();
    let mut push = |field: &str, problem: Problem| {
        errors.push(FieldError {
            field: format!("{LAB_TABLE}.{field}"),
            problem,
        })
    };
    if !lab.offset_scale_m.is_finite() || lab.offset_scale_m < 0.0 {
        push("offset_scale_m", Problem::Negative(lab.offset_scale_m));
    }
    if !(0.0..=1e6).contains(&lab.teacher_weight) {
        push("teacher_weight", Problem::Negative(lab.teacher_weight));
    }
    if !(0.0..=10.0).contains(&lab.shaping) {
        push(
            "shaping",
            Problem::OutOfRange {
                value: lab.shaping,
                min: 0.0,
                max: 10.0,
            },
        );
    }
    if !(lab.shaping_margin.is_finite() && lab.shaping_margin > 0.0) {
        push("shaping_margin", Problem::NotPositive(lab.shaping_margin));
    }
    let inconsistent = |why: &str| Problem::Inconsistent(why.to_string());
    if lab.shaping > 0.0 && c.maddpg.gamma >= 1.0 {
        push(
            "shaping",
            inconsistent("needs maddpg.gamma < 1: the potential is β ω1 ĉ_i / (1 − γ)"),
        );
    }
    if lab.critic_afterstate {
        if c.maddpg.critic_input != CriticInput::JointObservations {
            push(
                "critic_afterstate",
                inconsistent(
                    "moves the UAVs within the joint observations: set maddpg.critic_input = \"joint_observations\"",
                ),
            );
        }
        if lab.shaping > 0.0 {
            push(
                "critic_afterstate",
                inconsistent(
                    "cannot learn lab.shaping > 0: the shaped reward's −Φ(s) reads the positions before the move, which the afterstate hides",
                ),
            );
        }
        if lab.offset_scale_m > 0.0 {
            push(
                "critic_afterstate",
                inconsistent("needs offsets linear in the move: set lab.offset_scale_m = 0"),
            );
        }
    }
    if !ALGOS.contains(&lab.algo.as_str()) {
        push(
            "algo",
            inconsistent(&format!(
                "unknown learner `{}` (known: {})",
                lab.algo,
                ALGOS.join(", ")
            )),
        );
    }
    let o = &lab.option_dqn;
    let unit = |x: f64| (0.0..=1.0).contains(&x);
    for (field, ok, value) in [
        ("gamma", unit(o.gamma) && o.gamma < 1.0, o.gamma),
        ("lr", o.lr.is_finite() && o.lr > 0.0 && o.lr < 1.0, o.lr),
        ("tau", unit(o.tau) && o.tau > 0.0, o.tau),
        ("eps_start", unit(o.eps_start), o.eps_start),
        ("eps_end", unit(o.eps_end), o.eps_end),
        ("eps_fraction", unit(o.eps_fraction), o.eps_fraction),
        ("power_fraction", unit(o.power_fraction), o.power_fraction),
        (
            "updates_per_decision",
            o.updates_per_decision.is_finite() && (0.0..=64.0).contains(&o.updates_per_decision),
            o.updates_per_decision,
        ),
        (
            "grad_clip",
            o.grad_clip.is_finite() && o.grad_clip > 0.0,
            o.grad_clip,
        ),
    ] {
        if !ok {
            push(
                &format!("option_dqn.{field}"),
                inconsistent(&format!("{value} is out of its range (defaults.toml)")),
            );
        }
    }
    for (field, value, min, max) in [
        ("option_dqn.batch_size", o.batch_size, 1, 65_536),
        ("option_dqn.buffer", o.buffer, 1, 10_000_000),
        (
            "option_dqn.learning_starts",
            o.learning_starts,
            1,
            10_000_000,
        ),
        (
            "option_dqn.max_option_steps",
            o.max_option_steps as usize,
            1,
            10_000,
        ),
        ("option_dqn.stay_steps", o.stay_steps as usize, 1, 10_000),
        ("option_dqn.envs", o.envs, 1, 1024),
        (
            "option_vdn.decision_steps",
            lab.option_vdn.decision_steps as usize,
            1,
            10_000,
        ),
    ] {
        if !(min..=max).contains(&value) {
            push(
                field,
                inconsistent(&format!("{value} is outside {min}..={max}")),
            );
        }
    }
    if o.batch_size > o.buffer {
        push(
            "option_dqn.batch_size",
            inconsistent("exceeds lab.option_dqn.buffer"),
        );
    }
    if o.hidden.is_empty() || o.hidden.iter().any(|&h| h == 0 || h > 4096) {
        push(
            "option_dqn.hidden",
            inconsistent("needs one or more widths in 1..=4096"),
        );
    }
    let m = &lab.option_mappo;
    for (field, ok, value) in [
        ("gamma", unit(m.gamma) && m.gamma < 1.0, m.gamma),
        ("gae_lambda", unit(m.gae_lambda), m.gae_lambda),
        ("lr", m.lr.is_finite() && m.lr > 0.0 && m.lr < 1.0, m.lr),
        (
            "clip",
            m.clip.is_finite() && m.clip > 0.0 && m.clip < 1.0,
            m.clip,
        ),
        (
            "entropy",
            m.entropy.is_finite() && (0.0..=1.0).contains(&m.entropy),
            m.entropy,
        ),
        ("epochs", (1..=100).contains(&m.epochs), m.epochs as f64),
        (
            "minibatches",
            (1..=1024).contains(&m.minibatches),
            m.minibatches as f64,
        ),
    ] {
        if !ok {
            push(
                &format!("option_mappo.{field}"),
                inconsistent(&format!("{value} is out of its range (defaults.toml)")),
            );
        }
    }
    if m.hidden.is_empty() || m.hidden.iter().any(|&h| h == 0 || h > 4096) {
        push(
            "option_mappo.hidden",
            inconsistent("needs one or more widths in 1..=4096"),
        );
    }
    if lab.climb && !lab.claim {
        push(
            "climb",
            inconsistent("climbs around the claimed target that o_i carries: set lab.claim = true"),
        );
    }
    if lab.climb && lab.critic_afterstate {
        push(
            "climb",
            inconsistent("is not moved by lab.critic_afterstate: set one of them to false"),
        );
    }
    if lab.teacher_weight > 0.0 && !lab.claim {
        push(
            "teacher_weight",
            inconsistent("the teacher reads the claimed target from o_i: set lab.claim = true"),
        );
    }
    errors
}
