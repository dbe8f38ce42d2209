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
/// Values of the claimed target (`observation.claim`): (Δx, Δy, users needing service).
pub const PER_CLAIM: usize = 3;
/// Values of the climb's velocity (`observation.climb`): (v_x, v_y) / v_max.
pub const PER_CLIMB: usize = 2;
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
    /// o_i ends with the claimed target.
    pub claim: bool,
    /// ... and then with the climb's velocity.
    pub climb: bool,
    /// |o_i| = 3 + 3(N−1) + 3·slots + K (+ 3 with the claim, + 2 with the climb).
    pub obs: usize,
    /// |s| = 4M + K + 3N.
    pub state: usize,
}

impl Dims {
    pub fn new(n_uavs: usize, n_cells: usize, n_users: usize, n_slots: usize) -> Dims {
        Dims::with_extensions(n_uavs, n_cells, n_users, n_slots, false, false)
    }

    /// With the observation's extensions beyond the paper: the claimed target and the climb's
    /// velocity.
    pub fn with_extensions(
        n_uavs: usize,
        n_cells: usize,
        n_users: usize,
        n_slots: usize,
        claim: bool,
        climb: bool,
    ) -> Dims {
        Dims {
            n_uavs,
            n_cells,
            n_users,
            n_slots,
            claim,
            climb,
            obs: PER_UAV * n_uavs
                + PER_USER_SLOT * n_slots
                + n_cells
                + if claim { PER_CLAIM } else { 0 }
                + if climb { PER_CLIMB } else { 0 },
            state: STATE_PER_USER * n_users + n_cells + PER_UAV * n_uavs,
        }
    }

    pub fn from_config(c: &Config) -> Dims {
        Dims::with_extensions(
            c.uav.count as usize,
            n_sites(c.layout.rings) * c.layout.boresights_deg.len(),
            c.users.count as usize,
            c.observation.nearest_users as usize,
            c.observation.claim,
            c.observation.climb,
        )
    }

    /// Where each part of o_i starts.
    pub fn obs_layout(&self) -> ObsLayout {
        let users = PER_UAV * self.n_uavs;
        let cell_states = users + PER_USER_SLOT * self.n_slots;
        let claim = cell_states + self.n_cells;
        let climb = claim + if self.claim { PER_CLAIM } else { 0 };
        ObsLayout {
            users,
            cell_states,
            claim,
            climb,
        }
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

/// Where each part of o_i starts, in the order envsim's `View::observation` writes them: own
/// (x, y, P) at 0, then the partners', the user slots, the cell states, the claim and the climb. `claim` and `climb` are where those parts sit when o_i has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsLayout {
    pub users: usize,
    pub cell_states: usize,
    pub claim: usize,
    pub climb: usize,
}

/// Sites of a hexagonal layout with `rings` rings around the centre: 1 + 3r(r+1).
pub fn n_sites(rings: u32) -> usize {
    let r = rings as usize;
    1 + 3 * r * (r + 1)
}
