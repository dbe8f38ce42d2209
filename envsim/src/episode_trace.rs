//! One evaluation episode recorded step by step, for the top-down map: the geometry once, then
//! per step the cell states the radio saw, the UAV positions after the move, and which
//! sleeping-cell users were covered. Serialisable, so a figure can be redrawn from the file.

use crate::cells::CellState;
use crate::env::Env;
use crate::layout::Xy;

/// A cell's state as the map shows it (`Waking` apart from `Asleep`, unlike the observation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceCellState {
    Active,
    Asleep,
    Waking,
    Failed,
}

impl From<CellState> for TraceCellState {
    fn from(s: CellState) -> Self {
        match s {
            CellState::Active => TraceCellState::Active,
            CellState::Asleep => TraceCellState::Asleep,
            CellState::Waking { .. } => TraceCellState::Waking,
            CellState::Failed => TraceCellState::Failed,
        }
    }
}

/// One sector: its site and the direction it points to (degrees counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceCell {
    pub site: usize,
    pub boresight_deg: f64,
}

/// One step t of the episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceStep {
    /// s_k(t), the states the step's radio used.
    pub cells: Vec<TraceCellState>,
    /// UAV positions after the step's move.
    pub uav_xy_m: Vec<Xy>,
    /// Sleeping-cell users (indices into `users_xy_m`) whose rate met their demand.
    pub covered: Vec<u32>,
    /// Sleeping-cell users that were not covered.
    pub uncovered: Vec<u32>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeTrace {
    pub policy: String,
    /// Index of the evaluation episode, and its seed.
    pub episode: u32,
    pub episode_seed: u64,
    /// The UAVs' flight area: x_lo, x_hi, y_lo, y_hi, metres.
    pub area_m: [f64; 4],
    pub sites_xy_m: Vec<Xy>,
    /// The hexagon circumradius ISD/√3: how far a sector reaches on the map.
    pub cell_radius_m: f64,
    pub cells: Vec<TraceCell>,
    pub users_xy_m: Vec<Xy>,
    /// UAV positions at reset, before the first move.
    pub uav_start_xy_m: Vec<Xy>,
    pub steps: Vec<TraceStep>,
}

/// Records a trace while an episode runs (`evaluation::evaluate_traced` drives it).
pub(crate) struct TraceRecorder {
    trace: EpisodeTrace,
    users: Vec<u32>,
    cells: Vec<TraceCellState>,
}

impl TraceRecorder {
    /// After `env.reset`.
    pub(crate) fn start(
        env: &Env,
        policy: &str,
        episode: u32,
        episode_seed: u64,
        isd_m: f64,
    ) -> Self {
        let a = env.layout.area;
        TraceRecorder {
            trace: EpisodeTrace {
                policy: policy.to_string(),
                episode,
                episode_seed,
                area_m: [a.x_lo_m, a.x_hi_m, a.y_lo_m, a.y_hi_m],
                sites_xy_m: env.layout.sites_xy_m.clone(),
                cell_radius_m: isd_m / 3f64.sqrt(),
                cells: env
                    .layout
                    .cells
                    .iter()
                    .map(|c| TraceCell {
                        site: c.site,
                        boresight_deg: c.boresight_deg,
                    })
                    .collect(),
                users_xy_m: env.users_xy_m().to_vec(),
                uav_start_xy_m: env.uav_xy_m().to_vec(),
                steps: Vec::with_capacity(env.steps() as usize),
            },
            users: Vec::new(),
            cells: Vec::new(),
        }
    }

    /// Before `env.step`: the sleeping-cell users and cell states of this step.
    pub(crate) fn before(&mut self, env: &Env) {
        self.users.clear();
        self.users.extend_from_slice(&env.links().users);
        self.cells.clear();
        self.cells
            .extend(env.cell_states().iter().map(|&s| TraceCellState::from(s)));
    }

    /// After `env.step`: its coverage (aligned with the users taken in `before`).
    pub(crate) fn after(&mut self, env: &Env) {
        let covered = &env.coverage().covered;
        let (mut yes, mut no) = (Vec::new(), Vec::new());
        for (&u, &c) in self.users.iter().zip(covered) {
            if c { yes.push(u) } else { no.push(u) }
        }
        self.trace.steps.push(TraceStep {
            cells: self.cells.clone(),
            uav_xy_m: env.uav_xy_m().to_vec(),
            covered: yes,
            uncovered: no,
        });
    }

    pub(crate) fn finish(self) -> EpisodeTrace {
        self.trace
    }
}
