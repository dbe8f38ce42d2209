//! Target choice with temporal abstraction (`lab.algo = "option_dqn"`, and `option_vdn` and
//! `option_mappo` over the same choices): the targets, the controller that flies to them and stops, when a decision
//! ends, the option's discounted return, and training runs that are reproducible and log every
//! episode.

use uavnes_envsim::{Action, Env, Policy};
use uavnes_lab::LabConfig;
use uavnes_lab::option_dqn::{
    Draw, OptionPolicy, OptionReturn, Targets, Trained, cell_centre_xy_m,
};
use uavnes_shared::Config;
use uavnes_shared::nn::{Head, Mlp, MlpShape};
use uavnes_shared::streams::{Stream, rng};

fn config(overrides: &[&str]) -> Config {
    let mut b = uavnes_lab::config_builder().set("lab.algo=\"option_dqn\"");
    for o in overrides {
        b = b.set(o);
    }
    b.build().unwrap()
}

/// A Q-network whose every output is 0, so the greedy choice is always the first: cell 0.
fn zero_q(c: &Config, env: &Env) -> Mlp {
    let mut q = Mlp::new(
        MlpShape {
            sizes: vec![env.dims.obs, 8, Targets::new(c).len()],
            head: Head::Linear,
        },
        &mut rng(1, Stream::Init, 0),
    );
    q.params_mut().iter_mut().for_each(|w| *w = 0.0);
    q
}

#[test]
fn the_targets_are_the_cells_centres_the_users_centroid_and_stay() {
    let c = config(&[]);
    let mut env = Env::with_spec(&c, &uavnes_lab::env_spec(&c));
    env.reset(7);
    let t = Targets::new(&c);
    let layout = uavnes_envsim::layout::Layout::new(&c.layout);
    assert_eq!(t.len(), layout.n_cells() + 2);
    for k in 0..layout.n_cells() {
        let p = t.target_xy_m(&env, 0, k);
        assert_eq!(p, cell_centre_xy_m(&layout, c.layout.isd_m, k));
        // A third of the inter-site distance from the cell's site, unless the area clamps it.
        let s = layout.sites_xy_m[layout.cells[k].site];
        assert!((p[0] - s[0]).hypot(p[1] - s[1]) <= c.layout.isd_m / 3.0 + 1e-9);
    }
    // The three sectors of a site point apart.
    let (a, b) = (t.target_xy_m(&env, 0, 0), t.target_xy_m(&env, 0, 1));
    assert!((a[0] - b[0]).hypot(a[1] - b[1]) > 100.0);
    // Stay is where the UAV is; so is the centroid when it sees no user.
    let q = env.uav_xy_m()[1];
    assert_eq!(t.target_xy_m(&env, 1, t.len() - 1), q);
    let centroid = t.target_xy_m(&env, 1, t.len() - 2);
    let view = env.view();
    let (_, seen) = view.nearest_users(
        q,
        c.observation.nearest_users as usize,
        c.observation.radius_m,
    );
    if seen == 0 {
        assert_eq!(centroid, q);
    } else {
        assert!((centroid[0] - q[0]).hypot(centroid[1] - q[1]) <= c.observation.radius_m);
    }
}

#[test]
fn the_controller_flies_straight_to_the_target_stops_and_then_decides_again() {
    let c = config(&["lab.option_dqn.max_option_steps=200"]);
    let spec = uavnes_lab::env_spec(&c);
    let mut env = Env::with_spec(&c, &spec);
    env.reset(3);
    let o = LabConfig::of(&c).option_dqn;
    let mut p = OptionPolicy::new(&c, &o, zero_q(&c, &env));
    p.reset(&env, 1);
    let target = Targets::new(&c).target_xy_m(&env, 0, 0);
    let n = env.dims.n_uavs;
    let mut actions = vec![Action::default(); n];
    let mut decisions = vec![0u32; n];
    let start = env.uav_xy_m()[0];
    let d0 = (target[0] - start[0]).hypot(target[1] - start[1]);
    let step_m = env.limits.v_max_mps * env.dt_s();
    let flight_steps = (d0 / step_m).ceil() as u32;
    let mut last_d = d0;
    for t in 0..flight_steps {
        p.act_with(&env, &mut actions, |i, _, _| decisions[i] += 1);
        let a = actions[0];
        assert!((a.power_w - o.power_fraction * c.uav.p_max_w).abs() < 1e-9);
        env.step(&actions);
        let q = env.uav_xy_m()[0];
        let d = (target[0] - q[0]).hypot(target[1] - q[1]);
        // Full speed while far, straight on: the distance falls by v_max·Δt a step.
        if t + 1 < flight_steps {
            assert!(
                (last_d - d - step_m).abs() < 1e-6,
                "step {t}: {last_d} -> {d}"
            );
        }
        last_d = d;
    }
    assert!(last_d < 1e-6, "arrived: {last_d} m left");
    assert_eq!(decisions[0], 1, "one decision for the whole transit");
    // Arrived, the decision ends; the next (again cell 0) holds the UAV there at v = 0.
    p.act_with(&env, &mut actions, |i, previous, _| {
        decisions[i] += 1;
        if i == 0 {
            assert_eq!(previous, Some(0));
        }
    });
    assert_eq!(decisions[0], 2);
    assert_eq!(actions[0].v_mps, [0.0, 0.0]);
}

#[test]
fn a_decision_ends_after_its_step_limit_short_of_its_target() {
    let c = config(&["lab.option_dqn.max_option_steps=2"]);
    let mut env = Env::with_spec(&c, &uavnes_lab::env_spec(&c));
    env.reset(3);
    let o = LabConfig::of(&c).option_dqn;
    let mut p = OptionPolicy::new(&c, &o, zero_q(&c, &env));
    p.reset(&env, 1);
    let mut actions = vec![Action::default(); env.dims.n_uavs];
    let mut starts = Vec::new();
    for t in 0..6 {
        p.act_with(&env, &mut actions, |i, _, _| {
            if i == 0 {
                starts.push(t)
            }
        });
        env.step(&actions);
    }
    let t = Targets::new(&c).target_xy_m(&env, 0, 0);
    let q = env.uav_xy_m()[0];
    assert!(
        (t[0] - q[0]).hypot(t[1] - q[1]) > 1.0,
        "still short of cell 0"
    );
    assert_eq!(starts, [0, 2, 4]);
}

#[test]
fn with_fixed_steps_the_fleet_decides_together_and_arrival_does_not_end_a_decision() {
    let c = config(&[]);
    let mut env = Env::with_spec(&c, &uavnes_lab::env_spec(&c));
    env.reset(3);
    let o = LabConfig::of(&c).option_dqn;
    let mut p = OptionPolicy::new(&c, &o, zero_q(&c, &env));
    p.fixed_steps = Some(4);
    p.reset(&env, 1);
    let n = env.dims.n_uavs;
    let mut actions = vec![Action::default(); n];
    let mut starts = vec![Vec::new(); n];
    // 60 steps at up to 20 m/s: every UAV reaches cell 0's centre on the way.
    for t in 0..60 {
        p.act_with(&env, &mut actions, |i, _, _| starts[i].push(t));
        env.step(&actions);
    }
    let every_4: Vec<u32> = (0..15).map(|k| 4 * k).collect();
    for s in &starts {
        assert_eq!(s, &every_4);
    }
    let target = Targets::new(&c).target_xy_m(&env, 0, 0);
    for q in env.uav_xy_m() {
        assert!((q[0] - target[0]).hypot(q[1] - target[1]) < 1e-6);
    }
}

/// The option's return is the discounted sum of its steps' rewards, and its bootstrap
/// discount γ^τ: the SMDP target y = R + γ^τ·max Q(o').
#[test]
fn an_options_return_discounts_each_step_and_its_bootstrap_by_its_length() {
    let mut d = OptionReturn::new(2);
    d.start(&[1.0, 2.0]);
    for r in [1.0, 2.0, 4.0] {
        d.add(r, 0.5);
    }
    assert_eq!(d.ret, 1.0 + 0.5 * 2.0 + 0.25 * 4.0);
    assert_eq!(d.discount, 0.125);
    assert_eq!(d.start_obs, [1.0, 2.0]);
    d.start(&[3.0, 4.0]);
    assert_eq!((d.ret, d.discount), (0.0, 1.0));
}

fn trained(algo: &str, seed: u64, dir: &std::path::Path) -> Trained {
    let c = config(&[
        &format!("lab.algo=\"{algo}\""),
        "lab.option_dqn.envs=2",
        "lab.option_dqn.learning_starts=32",
        "lab.option_dqn.batch_size=16",
        "lab.option_dqn.hidden=[16]",
    ]);
    let spec = uavnes_lab::env_spec(&c);
    let path = dir.join(format!("{algo}-{seed}-{}.csv", std::process::id()));
    let mut seen = Vec::new();
    let mut push = |k, _: &_| seen.push(k);
    let progress: &mut dyn FnMut(u64, &_) = &mut push;
    let t = match algo {
        "option_dqn" => uavnes_lab::option_dqn::train(&c, &spec, seed, 3, &path, progress),
        "option_mappo" => uavnes_lab::option_mappo::train(&c, &spec, seed, 3, &path, progress),
        _ => uavnes_lab::option_vdn::train(&c, &spec, seed, 3, &path, progress),
    }
    .unwrap();
    assert_eq!(seen, [1, 2, 3]);
    let rows = uavnes_learner::train::metrics::read_metrics(&path).unwrap();
    assert_eq!(rows.len(), 3);
    assert!(t.updates > 0, "{algo}: learning started within 3 episodes");
    std::fs::remove_file(&path).unwrap();
    t
}

/// SMDP GAE: each decision's δ discounts its bootstrap by its own γ^τ, and the advantage of the
/// next decision by γ^τ·λ; the last bootstraps from the value at the time limit.
#[test]
fn gae_over_decisions_of_different_lengths_discounts_each_by_its_own_gamma_tau() {
    use uavnes_lab::option_mappo::gae;
    // Two decisions: R = 1 over τ = 1 (γ^τ = 0.5), R = 2 over τ = 2 (γ^τ = 0.25).
    let (ret, disc) = ([1.0, 2.0], [0.5, 0.25]);
    let values = [0.5f32, 1.0, 4.0];
    let a = gae(&ret, &disc, &values, 0.5);
    let d1 = 2.0 + 0.25 * 4.0 - 1.0;
    let d0 = 1.0 + 0.5 * 1.0 - 0.5;
    assert_eq!(a[1], (d1 as f32, (d1 + 1.0) as f32));
    let a0 = d0 + 0.5 * 0.5 * d1;
    assert_eq!(a[0], (a0 as f32, (a0 + 0.5) as f32));
    // λ = 1 with γ^τ = 1: the advantage is the undiscounted return to go minus V.
    let a = gae(&[1.0, 1.0, 1.0], &[1.0; 3], &[0.0, 0.0, 0.0, 2.0], 1.0);
    assert_eq!(a.iter().map(|x| x.1).collect::<Vec<_>>(), [5.0, 4.0, 3.0]);
}

#[test]
fn training_logs_every_episode_and_is_the_same_run_for_the_same_seed() {
    let dir = std::env::temp_dir();
    for algo in ["option_dqn", "option_vdn", "option_mappo"] {
        let (a, b, other) = (
            trained(algo, 5, &dir),
            trained(algo, 5, &dir),
            trained(algo, 6, &dir),
        );
        assert_eq!(a.updates, b.updates, "{algo}");
        assert_eq!(a.policy.q.params(), b.policy.q.params(), "{algo}");
        assert_ne!(a.policy.q.params(), other.policy.q.params(), "{algo}");
        assert_eq!(a.policy.name(), algo);
    }
}

#[test]
fn with_the_mask_no_choice_is_an_active_cell_greedy_or_exploring() {
    let c = config(&["lab.option_dqn.mask_active_cells=true"]);
    let spec = uavnes_lab::env_spec(&c);
    let cells = spec.obs.range("cell_states").unwrap();
    let mut env = Env::with_spec(&c, &spec);
    let o = LabConfig::of(&c).option_dqn;
    let targets = Targets::new(&c);
    let n = env.dims.n_uavs;
    let mut actions = vec![Action::default(); n];
    let mut active_offered = 0;
    for (seed, epsilon) in [(1, 0.0), (2, 1.0), (3, 0.5)] {
        // A random Q-network: unmasked, its greedy choice would often be an active cell.
        let q = Mlp::new(
            MlpShape {
                sizes: vec![env.dims.obs, 8, targets.len()],
                head: Head::Linear,
            },
            &mut rng(seed, Stream::Init, 0),
        );
        let mut p = OptionPolicy::new(&c, &o, q);
        env.reset(seed);
        p.reset(&env, seed);
        p.draw = Draw::EpsilonGreedy(epsilon);
        for _ in 0..100 {
            let mut seen = vec![None; n];
            p.act_with(&env, &mut actions, |i, _, o_i| seen[i] = Some(o_i.to_vec()));
            for (i, o_i) in seen.iter().enumerate() {
                let Some(o_i) = o_i else { continue };
                let a = p.choice(i).unwrap();
                let states = &o_i[cells.clone()];
                active_offered += states.iter().filter(|&&s| s == 1.0).count();
                assert!(
                    a >= states.len() || states[a] != 1.0,
                    "chose active cell {a}"
                );
            }
            env.step(&actions);
        }
    }
    assert!(active_offered > 0, "some cells were active");
}

/// Through the seam `train --algo` uses: each name selects its learner, whose policy carries
/// the name, and the trained network is left as safetensors in PyTorch's `nn.Linear` layout.
#[test]
fn each_option_learner_is_selected_by_name_and_leaves_its_network_as_safetensors() {
    let dir = std::env::temp_dir().join(format!("uavnes-algo-seam-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["option_dqn", "option_vdn", "option_mappo"] {
        let c = config(&[
            &format!("lab.algo=\"{name}\""),
            "lab.option_dqn.envs=1",
            "lab.option_dqn.hidden=[8]",
            "lab.option_mappo.hidden=[8]",
        ]);
        let algo = uavnes_lab::algo(&c).expect("a lab learner");
        assert_eq!(algo.name, name);
        let (metrics, weights) = (dir.join("metrics.csv"), dir.join("policy.safetensors"));
        let spec = uavnes_lab::env_spec(&c);
        let mut progress = |_: u64, _: &_| {};
        let policy = (algo.train)(&mut uavnes_learner::extensions::AlgoRun {
            config: &c,
            env: &spec,
            seed: 1,
            episodes: 1,
            metrics_csv: &metrics,
            weights: &weights,
            progress: &mut progress,
        })
        .unwrap();
        assert_eq!(policy.name(), name);
        let bytes = std::fs::read(&weights).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let obs = spec.obs.len();
        let choices = Targets::new(&c).len();
        assert_eq!(
            header["policy.0.weight"]["shape"],
            serde_json::json!([8, obs])
        );
        assert_eq!(
            header["policy.1.weight"]["shape"],
            serde_json::json!([choices, 8])
        );
        assert_eq!(header["policy.1.bias"]["dtype"], "F32");
    }
    assert!(uavnes_lab::algo(&config(&["lab.algo=\"maddpg\""])).is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}
