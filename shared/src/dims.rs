//! The sizes every network, row and wire message is built from, derived once from the config.

use crate::config::{Config, CriticInput};

/// Per-agent action: (v_x, v_y, P).
pub const ACTION_DIM: usize = 3;
/// Values per user in the global state: (x, y, R_req, needs-service).
pub const STATE_PER_USER: usize = 4;
/// Values per UAV in observations and the global state: (x, y, P).
pub const PER_UAV: usize = 3;
/// Values per observed user slot: (Δx, Δy, R_req).
pub const PER_USER_SLOT: usize = 3;
/// Most observed user slots an observation can carry.
pub const MAX_SLOTS: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// N.
    pub n_uavs: usize,
    /// K.
    pub n_cells: usize,
    /// M.
    pub n_users: usize,
    /// Observed user slots per UAV.
    pub n_slots: usize,
    /// |o_i|: 3 + 3(N−1) + 3·slots + K for the paper's o_i (eq. 24), more with the lab's parts.
    pub obs: usize,
    /// |s| = 4M + K + 3N.
    pub state: usize,
}

impl Dims {
    /// The paper's o_i.
    pub fn new(n_uavs: usize, n_cells: usize, n_users: usize, n_slots: usize) -> Dims {
        Dims {
            n_uavs,
            n_cells,
            n_users,
            n_slots,
            obs: PER_UAV * n_uavs + PER_USER_SLOT * n_slots + n_cells,
            state: STATE_PER_USER * n_users + n_cells + PER_UAV * n_uavs,
        }
    }

    /// The config's sizes with the paper's o_i.
    pub fn from_config(c: &Config) -> Dims {
        Dims::new(
            c.uav.count as usize,
            n_sites(c.layout.rings) * c.layout.boresights_deg.len(),
            c.users.count as usize,
            c.observation.nearest_users as usize,
        )
    }

    /// The same sizes with an o_i of `obs` values (an observation layout with more parts).
    pub fn with_obs(self, obs: usize) -> Dims {
        Dims { obs, ..self }
    }

    /// Width of what a critic sees besides the actions: s, or o_1..o_N.
    pub fn critic_context(&self, kind: CriticInput) -> usize {
        match kind {
            CriticInput::GlobalState => self.state,
            CriticInput::JointObservations => self.n_uavs * self.obs,
        }
    }

    /// Input width of one centralised critic: its context and all N actions.
    pub fn critic_input(&self, kind: CriticInput) -> usize {
        self.critic_context(kind) + self.n_uavs * ACTION_DIM
    }

    /// The joint action a = (a_1..a_N).
    pub fn joint_action(&self) -> usize {
        self.n_uavs * ACTION_DIM
    }
}

/// Sites of a hexagonal layout with `rings` rings around the centre: 1 + 3r(r+1).
pub fn n_sites(rings: u32) -> usize {
    let r = rings as usize;
    1 + 3 * r * (r + 1)
}
