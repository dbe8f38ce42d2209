//! Where QoS-Aware Greedy's lead over KNN-Fixed comes from. Greedy searches on step t's own
//! channel (SCENARIO.md), whose small-scale fading is redrawn every step; a policy of o_i never
//! sees it. This probe evaluates Greedy on causal stand-ins (`baselines.greedy_channel`), Greedy
//! that knows the fading of each UAV's k nearest users only, Greedy that stops moving at step
//! t₀, and KNN-Fixed refined by a hover-first search, each paired with Greedy over the same
//! episodes. docs/experiments.md (session 10) has the numbers.
//!
//! `cargo run --release -p uavnes-envsim --example greedy_information [EPISODES [SEED [KEY=VALUE…]]]`
//! (default 15 and evaluation seed 1: the main job's evaluation episodes).

use uavnes_envsim::action::{Action, move_uav};
use uavnes_envsim::baselines::{Greedy, KnnFixed, Policy, candidate_velocity};
use uavnes_envsim::env::Env;
use uavnes_envsim::evaluation::{MeanCi, PolicyEvaluation, evaluate};
use uavnes_envsim::radio::{Coverage, Links};
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;

/// Greedy until step `until`, then hovering where it is at its last power.
struct FrozenGreedy {
    greedy: Greedy,
    until: u32,
    last: Vec<Action>,
}

impl Policy for FrozenGreedy {
    fn name(&self) -> &str {
        "frozen greedy"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.greedy.reset(env, seed);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        if env.t() < self.until {
            self.greedy.act(env, actions);
            self.last.clear();
            self.last.extend_from_slice(actions);
        } else {
            for (a, last) in actions.iter_mut().zip(&self.last) {
                *a = Action {
                    v_mps: [0.0, 0.0],
                    power_w: last.power_w,
                };
            }
        }
    }
}

/// Greedy that knows step t's fading only on each UAV's links to its `k` nearest
/// sleeping-cell users (what an o_i of k observed users could carry), the mean elsewhere.
struct NearFadingGreedy {
    greedy: Greedy,
    k: usize,
    links: Links,
    order: Vec<usize>,
}

impl Policy for NearFadingGreedy {
    fn name(&self) -> &str {
        "greedy, nearest users' fading"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.greedy.reset(env, seed);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        self.links.clone_from(env.links());
        let n = env.dims.n_uavs;
        for (i, q) in env.uav_xy_m().iter().enumerate() {
            let d = |s: usize| {
                let u = self.links.xy_m[s];
                (u[0] - q[0]).hypot(u[1] - q[1])
            };
            self.order.clear();
            self.order.extend(0..self.links.len());
            self.order.sort_by(|&a, &b| d(a).total_cmp(&d(b)));
            for &s in self.order.iter().skip(self.k) {
                self.links.fading[s * n + i] = 1.0;
            }
        }
        self.greedy.act_on(env, &self.links, actions);
    }
}

/// KNN-Fixed's flight; within one step of its target, each UAV in turn takes the best of
/// hover and 8 headings at `speed_mps`, times Greedy's power levels, on step t's own channel,
/// moving only when that covers strictly more users than hovering: the most a low-energy
/// policy gains from knowing the channel at KNN-Fixed's positions.
struct RefinedKnn {
    knn: KnnFixed,
    speed_mps: f64,
    levels: Vec<f64>,
    knn_actions: Vec<Action>,
    links: Links,
    coverage: Coverage,
}

impl Policy for RefinedKnn {
    fn name(&self) -> &str {
        "refined knn"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.knn.reset(env, seed);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        let (ch, l, dt) = (&env.channel, env.limits, env.dt_s());
        self.knn_actions.resize(actions.len(), Action::default());
        self.knn.act(env, &mut self.knn_actions);
        self.links.clone_from(env.links());
        let mut positions = env.uav_xy_m().to_vec();
        let mut powers = vec![0.75 * l.p_max_w; actions.len()];
        self.links.set_positions(ch, &positions);
        for i in 0..actions.len() {
            let q = positions[i];
            let v = self.knn_actions[i].v_mps;
            let mut chosen = Action {
                v_mps: v,
                power_w: 0.75 * l.p_max_w,
            };
            if v[0].hypot(v[1]) * dt <= 1.0 {
                let mut best = (0u32, [0.0, 0.0], 0.75);
                for h in 0..=8u32 {
                    let v = candidate_velocity(h, 8, self.speed_mps);
                    self.links
                        .set_uav_position(ch, i, move_uav(&env.layout.area, q, v, dt));
                    for &level in &self.levels {
                        let mut capped = powers.clone();
                        capped[i] = level * l.p_max_w;
                        l.cap_powers(&mut capped);
                        self.links.evaluate(ch, &capped, &mut self.coverage);
                        let covered = self.coverage.total_covered();
                        if covered > best.0 || (h == 0 && level == self.levels[0]) {
                            best = (covered, v, level);
                        }
                    }
                }
                chosen = Action {
                    v_mps: best.1,
                    power_w: best.2 * l.p_max_w,
                };
            }
            actions[i] = chosen;
            powers[i] = chosen.power_w;
            positions[i] = move_uav(&env.layout.area, q, chosen.v_mps, dt);
            self.links.set_uav_position(ch, i, positions[i]);
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let episodes: u32 = args
        .get(1)
        .map(|s| s.parse().expect("EPISODES: a positive integer"))
        .unwrap_or(15);
    let seed: u64 = args
        .get(2)
        .map(|s| s.parse().expect("SEED: a non-negative integer"))
        .unwrap_or(1);
    let config = |extra: &[&str]| -> Config {
        let mut b = ConfigBuilder::new();
        for kv in args
            .iter()
            .skip(3)
            .map(String::as_str)
            .chain(extra.iter().copied())
        {
            b = b.set(kv);
        }
        b.build().unwrap_or_else(|e| {
            eprintln!("greedy_information: {e}");
            std::process::exit(2)
        })
    };
    let c = config(&[]);
    let run = |p: &mut dyn Policy, c: &Config| evaluate(c, p, episodes, seed, |_| {});
    let greedy = run(&mut Greedy::new(&c), &c);
    println!(
        "{:<48} {:>8} {:>16} {:>7} {:>7} {:>9} {:>6}",
        "policy", "coverage", "vs Greedy (pts)", "t<25", "t≥50", "reward", "kJ"
    );
    let line = |name: &str, e: &PolicyEvaluation| {
        let paired: Vec<f64> = e
            .episodes
            .iter()
            .zip(&greedy.episodes)
            .map(|(a, g)| 100.0 * (a.coverage - g.coverage))
            .collect();
        let d = MeanCi::of(&paired);
        let window = |a: usize, b: usize| {
            100.0 * e.coverage_by_step[a..b].iter().sum::<f64>() / (b - a) as f64
        };
        let s = e.summary();
        let steps = e.coverage_by_step.len();
        println!(
            "{name:<48} {:>7.1}% {:>+8.1} ± {:>4.1} {:>6.1}% {:>6.1}% {:>9.4} {:>6.1}",
            100.0 * s.coverage.mean,
            d.mean,
            d.ci95,
            window(0, 25.min(steps)),
            window((steps / 2).min(steps), steps),
            s.reward_per_step.mean,
            s.uav_energy_j.mean / 1e3
        );
    };
    line("KNN-Fixed", &run(&mut KnnFixed::new(&c), &c));
    line("Greedy (step t's own channel)", &greedy);
    for (name, value) in [
        ("Greedy, UAV fading at its mean", "mean_fading"),
        ("Greedy, step t − 1's channel", "last"),
    ] {
        let c = config(&[&format!("baselines.greedy_channel={value}")]);
        line(name, &run(&mut Greedy::new(&c), &c));
    }
    for k in [5, 10, 20] {
        let mut p = NearFadingGreedy {
            greedy: Greedy::new(&c),
            k,
            links: Links::default(),
            order: Vec::new(),
        };
        line(
            &format!("Greedy, fading of each UAV's {k} nearest users"),
            &run(&mut p, &c),
        );
    }
    for until in [30, 50, 75] {
        let mut p = FrozenGreedy {
            greedy: Greedy::new(&c),
            until,
            last: Vec::new(),
        };
        line(
            &format!("Greedy, hovering from step {until}"),
            &run(&mut p, &c),
        );
    }
    let mut refined = RefinedKnn {
        knn: KnnFixed::new(&c),
        speed_mps: 10.0,
        levels: c.baselines.greedy_power_levels.clone(),
        knn_actions: Vec::new(),
        links: Links::default(),
        coverage: Coverage::default(),
    };
    line(
        "KNN-Fixed, then a hover-first search at 10 m/s",
        &run(&mut refined, &c),
    );
}
