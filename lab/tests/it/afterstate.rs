//! The critics' afterstate against the environment: moving o_t by the joint action gives the
//! positions, powers and offsets of o_{t+1}.

use rand::{Rng, SeedableRng};
use uavnes_envsim::Env;
use uavnes_lab::afterstate::Afterstate;
use uavnes_shared::dims::{ACTION_DIM, PER_UAV, PER_USER_SLOT};
use uavnes_shared::streams::StreamRng;

/// The (Δx, Δy) of the occupied user slots of every o_j in a joint observation.
fn user_offsets(env: &Env, obs: &[f32]) -> Vec<(usize, [f32; 2])> {
    let d = env.dims;
    let mut out = Vec::new();
    for j in 0..d.n_uavs {
        let users = j * d.obs + PER_UAV * d.n_uavs;
        for s in 0..d.n_slots {
            let at = users + PER_USER_SLOT * s;
            if obs[at..at + PER_USER_SLOT].iter().any(|&v| v != 0.0) {
                out.push((j, [obs[at], obs[at + 1]]));
            }
        }
    }
    out
}

/// Of the user offsets of `next`, the fraction that some offset of `now` of the same UAV
/// equals to 1e-5.
fn matched(now: &[(usize, [f32; 2])], next: &[(usize, [f32; 2])]) -> f64 {
    let hits = next
        .iter()
        .filter(|(j, u)| {
            now.iter()
                .any(|(k, v)| k == j && (u[0] - v[0]).abs() < 1e-5 && (u[1] - v[1]).abs() < 1e-5)
        })
        .count();
    hits as f64 / next.len().max(1) as f64
}

#[test]
fn the_moved_observation_is_the_next_one() {
    let c = uavnes_lab::config_builder()
        .set("lab.critic_afterstate=true")
        .build()
        .unwrap();
    let af = Afterstate::from_config(&c, &uavnes_lab::env_spec(&c).obs);
    let mut env = uavnes_lab::env(&c);
    let d = env.dims;
    let n = d.n_uavs;
    let mut rng = StreamRng::seed_from_u64(7);
    let (mut obs, mut next) = (vec![0f32; n * d.obs], vec![0f32; n * d.obs]);
    let (mut moved_hits, mut raw_hits, mut steps) = (0.0, 0.0, 0);
    for seed in [3u64, 4] {
        env.reset(seed);
        for _ in 0..60 {
            env.observations(&mut obs);
            // Inside eq. 1's disc, powers under the sum cap, away from the area's edge.
            let actions: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    let a = rng.random_range(0.0..0.7f32);
                    let h = rng.random_range(0.0..std::f32::consts::TAU);
                    [a * h.cos(), a * h.sin(), rng.random_range(-1.0..0.0)]
                })
                .collect();
            let flat: Vec<f32> = actions.iter().flatten().copied().collect();
            let mut row = Vec::new();
            af.critic_row(&obs, &flat, &mut row);
            let physical: Vec<_> = actions.iter().map(|a| env.limits.from_tanh(*a)).collect();
            if env.step(&physical).done {
                break;
            }
            env.observations(&mut next);
            let inside = (0..n).all(|j| {
                let at = j * d.obs;
                next[at].abs() < 0.9 && next[at + 1].abs() < 0.9
            });
            if !inside {
                continue;
            }
            // Every UAV's (x, y, P) in every o_j.
            for j in 0..n {
                for k in 0..PER_UAV * n {
                    let at = j * d.obs + k;
                    assert!(
                        (row[at] - next[at]).abs() < 1e-5,
                        "o_{j}[{k}]: moved {} vs next {}",
                        row[at],
                        next[at]
                    );
                }
            }
            let next_users = user_offsets(&env, &next);
            moved_hits += matched(&user_offsets(&env, &row[..af.context_len()]), &next_users);
            raw_hits += matched(&user_offsets(&env, &obs), &next_users);
            steps += 1;
        }
    }
    assert!(steps >= 40, "{steps} steps checked");
    let (moved, raw) = (moved_hits / steps as f64, raw_hits / steps as f64);
    // Users do not move, so an observed user's offset in o_{t+1} is its moved offset of o_t,
    // unless the set of nearest users changed; the unmoved offsets hardly ever are.
    assert!(
        moved > 0.9,
        "moved offsets match {moved:.3} of the next ones"
    );
    assert!(raw < 0.2, "raw offsets match {raw:.3} of the next ones");
    assert_eq!(row_actions_len(&af), n * ACTION_DIM);
}

fn row_actions_len(af: &Afterstate) -> usize {
    af.input_len() - af.actions_at()
}
