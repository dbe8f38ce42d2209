//! The one statistics type of a finished episode: what an actor reports with its batches, what
//! `metrics.csv` logs, what evaluation summarises and what the wire carries (as its
//! `#[repr(C)]` record, `uavnes_wire::EpisodeRecord`, converted in one place).

/// One episode's figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    /// Mean of C(t) over the steps that had sleeping-cell users; NaN when none had.
    pub coverage: f64,
    /// Mean over steps of Σ_i r_i / N.
    pub reward_per_step: f64,
    /// Σ_t Σ_i E_i, J.
    pub uav_energy_j: f64,
    /// Σ_t (Σ GBS + Σ UAV), J.
    pub system_energy_j: f64,
    /// Σ_t of the All-Cell-ON reference at the same loads, J.
    pub all_on_energy_j: f64,
    pub steps_with_sleeping_users: u32,
}
