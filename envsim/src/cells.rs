//! The operational state s_k(t) of every cell: the energy-saving decision at episode start, one
//! site's outage, the reactivation of a wrongly slept cell, and the All-Cell-ON mode.
//! The states are environment inputs, not decisions of the UAV controllers (paper sec. II).

use rand::Rng;
use uavnes_shared::config::{self, CellMode};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    Active,
    Asleep,
    /// Woken, serving again after `steps_left` more steps (T_react).
    Waking {
        steps_left: u32,
    },
    Failed,
}

impl CellState {
    pub fn is_active(self) -> bool {
        self == CellState::Active
    }

    /// The observation code: 1 active, 0 asleep (also while waking), −1 failed.
    pub fn code(self) -> f32 {
        match self {
            CellState::Active => 1.0,
            CellState::Asleep | CellState::Waking { .. } => 0.0,
            CellState::Failed => -1.0,
        }
    }
}

/// An outage drawn at reset: `site` fails at step `at_step` for the rest of the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outage {
    pub site: usize,
    pub at_step: u32,
}

#[derive(Debug, Clone)]
pub struct CellProcess {
    mode: CellMode,
    sleep_threshold_mbps: f64,
    outage_probability: f64,
    wake_threshold_mbps: f64,
    wake_after_steps: u32,
    reactivation_steps: u32,
    sectors_per_site: usize,
    states: Vec<CellState>,
    over_threshold_steps: Vec<u32>,
    outage: Option<Outage>,
    /// Set by a step that changed any state (KNN-Fixed re-plans on it).
    changed: bool,
}

impl CellProcess {
    pub fn new(c: &config::Cells, n_cells: usize, sectors_per_site: usize) -> Self {
        CellProcess {
            mode: c.mode,
            sleep_threshold_mbps: c.sleep_threshold_mbps,
            outage_probability: c.outage_probability,
            wake_threshold_mbps: c.wake_demand_factor * c.sleep_threshold_mbps,
            wake_after_steps: c.wake_after_steps,
            reactivation_steps: c.reactivation_steps,
            sectors_per_site,
            states: vec![CellState::Active; n_cells],
            over_threshold_steps: vec![0; n_cells],
            outage: None,
            changed: false,
        }
    }

    /// Episode start: sleep the cells whose forecast demand is below γ_th, and draw the outage.
    /// The outage is drawn in every mode, so All-Cell-ON sees the same random stream.
    pub fn reset<R: Rng>(&mut self, forecast_mbps: &[f64], steps: u32, rng: &mut R) {
        let n_sites = self.states.len() / self.sectors_per_site;
        let outage = rng.random::<f64>() < self.outage_probability;
        let site = rng.random_range(0..n_sites);
        let at_step = rng.random_range(0..(steps / 2).max(1));
        self.outage =
            (outage && self.mode == CellMode::EnergySaving).then_some(Outage { site, at_step });
        for (k, s) in self.states.iter_mut().enumerate() {
            *s = match self.mode {
                CellMode::AllOn => CellState::Active,
                CellMode::EnergySaving if forecast_mbps[k] < self.sleep_threshold_mbps => {
                    CellState::Asleep
                }
                CellMode::EnergySaving => CellState::Active,
            };
        }
        self.over_threshold_steps.iter_mut().for_each(|c| *c = 0);
        self.apply_outage(0);
        self.changed = false;
    }

    /// Advances to step `t` given the current demand of each cell's users.
    pub fn step(&mut self, t: u32, demand_mbps: &[f64]) {
        self.changed = false;
        if self.mode == CellMode::AllOn {
            return;
        }
        for k in 0..self.states.len() {
            match self.states[k] {
                CellState::Asleep => {
                    if demand_mbps[k] > self.wake_threshold_mbps {
                        self.over_threshold_steps[k] += 1;
                    } else {
                        self.over_threshold_steps[k] = 0;
                    }
                    if self.over_threshold_steps[k] >= self.wake_after_steps {
                        self.states[k] = CellState::Waking {
                            steps_left: self.reactivation_steps,
                        };
                        self.changed = true;
                    }
                }
                CellState::Waking { steps_left } => {
                    self.states[k] = if steps_left <= 1 {
                        self.changed = true;
                        CellState::Active
                    } else {
                        CellState::Waking {
                            steps_left: steps_left - 1,
                        }
                    };
                }
                CellState::Active | CellState::Failed => {}
            }
        }
        self.apply_outage(t);
    }

    fn apply_outage(&mut self, t: u32) {
        if let Some(o) = self.outage
            && o.at_step == t
        {
            let first = o.site * self.sectors_per_site;
            for s in &mut self.states[first..first + self.sectors_per_site] {
                *s = CellState::Failed;
            }
            self.changed = true;
        }
    }

    pub fn states(&self) -> &[CellState] {
        &self.states
    }

    pub fn mode(&self) -> CellMode {
        self.mode
    }

    pub fn outage(&self) -> Option<Outage> {
        self.outage
    }

    pub fn changed(&self) -> bool {
        self.changed
    }

    /// Overrides the states (conformance tests set explicit ones).
    pub fn set_states(&mut self, states: &[CellState]) {
        self.states.copy_from_slice(states);
        self.outage = None;
    }
}
