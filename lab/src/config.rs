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
}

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
