//! The afterstate map on its own: how it moves a UAV within joint observations, its features,
//! and its chain rule against finite differences.

use rand::Rng;
use rand::SeedableRng;
use uavnes_envsim::observation::UserSlots;
use uavnes_lab::afterstate::{Afterstate, Fields, SPEED_FEATURES};
use uavnes_lab::claim::ClaimPart;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::streams::StreamRng;

const PER_UAV: usize = 3;
const PER_USER_SLOT: usize = UserSlots::PER_SLOT;
const PER_CLAIM: usize = ClaimPart::LEN;

/// The default scenario's sizes with the claim in o_i.
struct Sizes {
    n_uavs: usize,
    n_slots: usize,
    n_cells: usize,
    obs: usize,
}

fn dims() -> Sizes {
    Sizes {
        n_uavs: 3,
        n_slots: 5,
        n_cells: 21,
        obs: 3 * 3 + 3 * 5 + 21 + 3,
    }
}

fn map(move_per_unit: f64, user_reach: f64) -> Afterstate {
    let d = dims();
    let fields = Fields {
        obs: d.obs,
        own: 0,
        partners: PER_UAV,
        users: PER_UAV * d.n_uavs,
        n_slots: d.n_slots,
        claim: Some(PER_UAV * d.n_uavs + PER_USER_SLOT * d.n_slots + d.n_cells),
    };
    Afterstate::new(d.n_uavs, fields, move_per_unit, user_reach)
}

/// A joint observation with some user slots and claims empty (all zeros), offsets
/// small enough that some fall inside the closeness reach.
fn observation(rng: &mut StreamRng) -> Vec<f32> {
    let d = dims();
    let mut obs: Vec<f32> = (0..d.n_uavs * d.obs)
        .map(|_| rng.random_range(-0.3..0.3))
        .collect();
    for i in 0..d.n_uavs {
        let users = i * d.obs + PER_UAV * d.n_uavs;
        let last_slot = users + PER_USER_SLOT * (d.n_slots - 1);
        obs[last_slot..last_slot + PER_USER_SLOT].fill(0.0);
        if i == 1 {
            let claim = users + PER_USER_SLOT * d.n_slots + d.n_cells;
            obs[claim..claim + PER_CLAIM].fill(0.0);
        }
    }
    obs
}

#[test]
fn act_moves_the_uav_everywhere_it_is_seen_and_its_offsets_back() {
    let d = dims();
    let af = map(0.1, 0.6);
    let mut rng = StreamRng::seed_from_u64(1);
    let raw = observation(&mut rng);
    let mut ctx = raw.clone();
    af.act(&mut ctx, 1, &[0.0; 3], &[0.5, -1.0, 0.2]);
    let moved: Vec<usize> = (0..ctx.len()).filter(|&k| ctx[k] != raw[k]).collect();
    // x, y and P of UAV 1 in o_0 (partner 0), o_1 (own), o_2 (partner 1).
    let at = |j: usize, slot: usize| j * d.obs + PER_UAV * slot;
    for (j, slot) in [(0, 1), (1, 0), (2, 2)] {
        assert!((ctx[at(j, slot)] - raw[at(j, slot)] - 0.05).abs() < 1e-6);
        assert!((ctx[at(j, slot) + 1] - raw[at(j, slot) + 1] + 0.1).abs() < 1e-6);
        assert_eq!(ctx[at(j, slot) + 2], 0.6);
    }
    // In o_1: 4 occupied user slots shifted by −Δ; the empty slot and the empty claim stay
    // zero.
    let users = d.obs + PER_UAV * d.n_uavs;
    for s in 0..4 {
        let k = users + PER_USER_SLOT * s;
        assert!((ctx[k] - raw[k] + 0.05).abs() < 1e-6);
        assert!((ctx[k + 1] - raw[k + 1] - 0.1).abs() < 1e-6);
    }
    assert_eq!(moved.len(), 9 + 2 * 4, "moved fields: {moved:?}");
    // Back to the raw positions from the afterstate of that action.
    af.act(&mut ctx, 1, &[0.5, -1.0, 0.2], &[0.0, 0.0, 0.0]);
    for k in 0..ctx.len() {
        let power = [at(0, 1) + 2, at(1, 0) + 2, at(2, 2) + 2].contains(&k);
        if !power {
            assert!((ctx[k] - raw[k]).abs() < 1e-6, "field {k}");
        }
    }
}

#[test]
fn features_are_the_speeds_and_the_closeness_of_each_field() {
    let d = dims();
    let af = map(0.05, 0.6);
    let mut rng = StreamRng::seed_from_u64(3);
    let obs = observation(&mut rng);
    let actions = [0.6f32, -0.8, 0.0, 0.0, 0.0, 1.0, 0.3, 0.4, -1.0];
    let mut row = Vec::new();
    af.critic_row(&obs, &actions, &mut row);
    assert_eq!(row.len(), af.input_len());
    let f = &row[af.context_len()..af.actions_at()];
    let per = af.features_per_agent();
    for (j, speed) in [1.0f32, 0.0, 0.5].iter().enumerate() {
        assert!((f[j * per] - speed).abs() < 1e-6);
        assert!((f[j * per + 1] - speed * speed).abs() < 1e-6);
    }
    // Agent 1's first user slot, after its (zero) move; its empty last slot and empty
    // claim give 0.
    let slot = d.obs + PER_UAV * d.n_uavs;
    let closeness = (1.0 - obs[slot].hypot(obs[slot + 1]) / 0.6).max(0.0);
    assert!((f[per + SPEED_FEATURES] - closeness).abs() < 1e-6);
    assert_eq!(f[per + SPEED_FEATURES + d.n_slots - 1], 0.0);
    assert_eq!(f[2 * per - 1], 0.0);
    assert_eq!(&row[af.actions_at()..], &actions);
}

/// For a linear Q(row) = w·row whose velocity columns weigh 0 (as the critic's do),
/// `chain` plus the power column's weight is the finite difference of Q(critic_row(o, a)).
#[test]
fn chain_is_the_derivative_of_the_critic_row() {
    let d = dims();
    let af = map(0.03, 0.4);
    let mut rng = StreamRng::seed_from_u64(2);
    let obs = observation(&mut rng);
    let mut w: Vec<f32> = (0..af.input_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    for c in af.velocity_columns() {
        w[c] = 0.0;
    }
    let q = |row: &[f32]| -> f64 { row.iter().zip(&w).map(|(x, w)| f64::from(x * w)).sum() };
    let actions = [0.3f32, -0.2, 0.1, -0.5, 0.7, -0.9, 0.05, 0.6, 0.4];
    let mut row = Vec::new();
    for agent in 0..d.n_uavs {
        af.critic_row(&obs, &actions, &mut row);
        let mut d_a = [0.0f32; 3];
        d_a[2] = w[af.actions_at() + agent * ACTION_DIM + 2];
        af.chain(&row, &w, agent, &mut d_a);
        let mut checked = 0;
        for k in 0..3 {
            let h = 1e-3;
            let at = |sign: f32| {
                let mut a = actions;
                a[agent * ACTION_DIM + k] += sign * h;
                let mut r = Vec::new();
                af.critic_row(&obs, &a, &mut r);
                q(&r)
            };
            let fd = (at(1.0) - at(-1.0)) / (2.0 * f64::from(h));
            assert!(
                (fd - f64::from(d_a[k])).abs() < 2e-3,
                "agent {agent} a[{k}]: finite difference {fd}, chain {}",
                d_a[k]
            );
            checked += usize::from(fd.abs() > 1e-3);
        }
        assert_eq!(
            checked, 3,
            "every component of agent {agent}'s action moves Q"
        );
    }
}
