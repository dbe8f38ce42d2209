//! Reading back what a run wrote: the evaluation's `eval.json` (for `uavnes report`).

use super::FigureError;
use std::path::Path;
use uavnes_envsim::behaviour::Behaviour;
use uavnes_envsim::evaluation::{EpisodeStats, PolicyEvaluation, QosContinuity};

/// Reads the `"policies"` of an `eval.json` (as `evaluation_report::write_outputs` writes it;
/// its `null`s, the NaNs, come back as NaN).
pub fn read_evaluation(path: &Path) -> Result<Vec<PolicyEvaluation>, FigureError> {
    let text = std::fs::read_to_string(path).map_err(|source| FigureError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |message: String| FigureError::Evaluation {
        path: path.to_path_buf(),
        message,
    };
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let policies = json["policies"]
        .as_array()
        .ok_or_else(|| bad("no `policies` array".into()))?;
    policies
        .iter()
        .map(|p| policy_from_json(p).map_err(|m| bad(m.into())))
        .collect()
}

fn policy_from_json(p: &serde_json::Value) -> Result<PolicyEvaluation, &'static str> {
    // serde_json writes a non-finite f64 as null.
    let num = |v: &serde_json::Value| {
        if v.is_null() {
            Some(f64::NAN)
        } else {
            v.as_f64()
        }
    };
    let nums =
        |v: &serde_json::Value| -> Option<Vec<f64>> { v.as_array()?.iter().map(num).collect() };
    let episode = |e: &serde_json::Value| -> Option<EpisodeStats> {
        Some(EpisodeStats {
            coverage: num(&e["coverage"])?,
            reward_per_step: num(&e["reward_per_step"])?,
            uav_energy_j: num(&e["uav_energy_j"])?,
            system_energy_j: num(&e["system_energy_j"])?,
            all_on_energy_j: num(&e["all_on_energy_j"])?,
            steps_with_sleeping_users: u32::try_from(e["steps_with_sleeping_users"].as_u64()?)
                .ok()?,
        })
    };
    let qos = |q: &serde_json::Value| -> Option<QosContinuity> {
        Some(QosContinuity {
            held_steps: u32::try_from(q["held_steps"].as_u64()?).ok()?,
            checked_steps: u32::try_from(q["checked_steps"].as_u64()?).ok()?,
        })
    };
    Ok(PolicyEvaluation {
        policy: p["policy"]
            .as_str()
            .ok_or("a policy without a name")?
            .to_string(),
        episodes: p["episodes"]
            .as_array()
            .and_then(|es| es.iter().map(episode).collect())
            .ok_or("malformed `episodes`")?,
        qos: p["qos"]
            .as_array()
            .and_then(|qs| qs.iter().map(qos).collect())
            .ok_or("malformed `qos`")?,
        // Absent from an eval.json written before behaviour was recorded.
        behaviour: match &p["behaviour"] {
            serde_json::Value::Null => Vec::new(),
            b => serde_json::from_value::<Vec<Behaviour>>(b.clone())
                .map_err(|_| "malformed `behaviour`")?,
        },
        reward_by_step: nums(&p["reward_by_step"]).ok_or("malformed `reward_by_step`")?,
        coverage_by_step: nums(&p["coverage_by_step"]).ok_or("malformed `coverage_by_step`")?,
        trace: None,
    })
}
