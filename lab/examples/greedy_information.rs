//! Where QoS-Aware Greedy's lead over KNN-Fixed comes from. Greedy searches on step t's own
//! channel (SCENARIO.md), whose small-scale fading is redrawn every step; a policy of o_i never
//! sees it. This probe evaluates Greedy on causal stand-ins (the mean fading, t − 1's links),
//! Greedy that knows the fading of each UAV's k nearest users only, Greedy that stops moving at
//! step t₀, KNN-Fixed refined by a hover-first search, and causal planners that climb the
//! expected coverage from KNN-Fixed's centres or the claimed cell, knowing all users or only
//! the 5 nearest, with the shadowing and the loads known or not, each paired with Greedy over
//! the same episodes. docs/experiments.md ("What Greedy knows", "Causal planners") has the
//! numbers.
//!
//! `cargo run --release -p uavnes-lab --features probes --example greedy_information [EPISODES [SEED [KEY=VALUE…]]]`
//! (default 15 and evaluation seed 1: the main job's evaluation episodes).

use rand::SeedableRng;
use uavnes_envsim::action::{Action, move_uav};
use uavnes_envsim::baselines::{Greedy, KnnFixed, Policy, candidate_velocity};
use uavnes_envsim::cells::CellState;
use uavnes_envsim::channel::ChannelModel;
use uavnes_envsim::env::Env;
use uavnes_envsim::evaluation::{MeanCi, PolicyEvaluation, evaluate};
use uavnes_envsim::layout::{Xy, distance_m};
use uavnes_envsim::radio::{Coverage, Links};
use uavnes_lab::claim::ClaimRule;
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::streams::StreamRng;

/// Greedy on a causal stand-in for step t's channel: the UAV links' fading at its mean
/// (`last = false`), or step t − 1's links as last measured (`last = true`; the episode's first
/// step, which has none, takes the mean fading).
struct CausalGreedy {
    greedy: Greedy,
    last: bool,
    links: Links,
    previous: Option<Links>,
}

impl Policy for CausalGreedy {
    fn name(&self) -> &str {
        "causal greedy"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.greedy.reset(env, seed);
        self.previous = None;
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        match self.previous.as_mut().filter(|_| self.last) {
            Some(previous) => std::mem::swap(&mut self.links, previous),
            None => {
                self.links.clone_from(env.links());
                self.links.fading.iter_mut().for_each(|f| *f = 1.0);
            }
        }
        self.greedy.act_on(env, &self.links, actions);
        if self.last {
            self.previous
                .get_or_insert_with(Links::default)
                .clone_from(env.links());
        }
    }
}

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
    /// Search on the UAV links at their mean fading (causal) instead of step t's.
    mean_fading: bool,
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
        if self.mean_fading {
            self.links.fading.iter_mut().for_each(|f| *f = 1.0);
        }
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

/// A causal planner that knows every sleeping-cell user, its demand and the cells' loads of
/// step t, but none of step t's fading (UAV or GBS links): it flies to KNN-Fixed's centres, then
/// climbs the expected coverage, E over `samples` fading draws (common to every candidate),
/// by hovering or moving 5, 10 or 20 m, one UAV after another, at KNN-Fixed's power. It
/// re-flies to the centres when the cell states change. An upper bound, as causal policies
/// go, on what placement beyond KNN-Fixed's centres gives.
struct ExpectedCoverageClimb {
    /// Where to fly first: KNN-Fixed, or the claim rule (a policy of o_i).
    start: Box<dyn Policy>,
    power_fraction: f64,
    samples: usize,
    /// Counts only the k nearest users within r metres (what o_i shows: 5 within 500 m).
    seen: Option<(usize, f64)>,
    seen_users: Vec<usize>,
    /// false: each draw redraws the users' GBS shadowing too (o_i does not carry it).
    shadowing_known: bool,
    /// P_BS · G_ℓj without shadowing, M × K, for `shadowing_known = false`.
    unshadowed_rx_w: Vec<f64>,
    rng: StreamRng,
    /// Per UAV: reached KNN-Fixed's centre since the cells last changed.
    climbing: Vec<bool>,
    /// Some(R): no memory; climb while within R of the claim rule's target (a policy of o_i).
    memoryless_radius_m: Option<f64>,
    /// false: every active cell at full load (o_i shows states, not loads).
    load_known: bool,
    cells: Vec<CellState>,
    knn_actions: Vec<Action>,
    draws: Vec<Links>,
    coverage: Coverage,
}

impl ExpectedCoverageClimb {
    fn expected_covered(&mut self, ch: &ChannelModel, i: usize, q: Xy, powers: &[f64]) -> u32 {
        let mut covered = 0;
        for links in &mut self.draws {
            links.set_uav_position(ch, i, q);
            links.evaluate(ch, powers, &mut self.coverage);
            covered += match self.seen {
                None => self.coverage.total_covered(),
                Some(_) => self
                    .seen_users
                    .iter()
                    .map(|&s| u32::from(self.coverage.covered[s]))
                    .sum(),
            };
        }
        covered
    }

    /// The sleeping-cell users UAV i's search counts: all, or its k nearest within r metres.
    fn see(&mut self, links: &Links, q: Xy) {
        self.seen_users.clear();
        if let Some((k, r)) = self.seen {
            let mut by_distance: Vec<(f64, usize)> = (0..links.len())
                .map(|s| (distance_m(q, links.xy_m[s]), s))
                .filter(|&(d, _)| d <= r)
                .collect();
            by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
            self.seen_users
                .extend(by_distance.iter().take(k).map(|&(_, s)| s));
        }
    }
}

impl Policy for ExpectedCoverageClimb {
    fn name(&self) -> &str {
        "expected-coverage climb"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.start.reset(env, seed);
        self.unshadowed_rx_w.clear();
        let per_site = env.layout.sectors_per_site();
        for &u in env.users_xy_m() {
            for (l, cell) in env.layout.cells.iter().enumerate() {
                let site = env.layout.sites_xy_m[l / per_site];
                let g = env.channel.gbs_gain_lin(site, cell.boresight_deg, u);
                self.unshadowed_rx_w.push(env.channel.gbs_power_w * g);
            }
        }
        self.rng = StreamRng::seed_from_u64(seed ^ 0x05ee_dc1b);
        self.cells.clear();
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        let (ch, l, dt, n) = (&env.channel, env.limits, env.dt_s(), actions.len());
        if self.cells != env.cell_states() {
            self.cells = env.cell_states().to_vec();
            self.climbing = vec![false; n];
        }
        self.knn_actions.resize(n, Action::default());
        self.start.act(env, &mut self.knn_actions);
        self.draws.resize(self.samples, Links::default());
        for links in &mut self.draws {
            links.clone_from(env.links());
            let mean = self.samples == 1;
            for f in &mut links.fading {
                *f = if mean {
                    1.0
                } else {
                    ch.rician_power(&mut self.rng)
                };
            }
            // Step t's GBS interference is redrawn too (eq. 8's Σ_ℓ η_ℓ P_BS |h_ℓj|²).
            let k = env.cell_states().len();
            let per_site = env.layout.sectors_per_site();
            let mut rx = vec![0.0; k];
            for (s, &j) in links.users.iter().enumerate() {
                let j = j as usize;
                if self.shadowing_known {
                    rx.copy_from_slice(&env.gbs_rx_w()[j * k..(j + 1) * k]);
                } else {
                    rx.copy_from_slice(&self.unshadowed_rx_w[j * k..(j + 1) * k]);
                    for site in rx.chunks_mut(per_site) {
                        let shadow = ch.shadowing_factor(&mut self.rng);
                        site.iter_mut().for_each(|r| *r *= shadow);
                    }
                }
                let mut interference = 0.0;
                for (l, rx) in rx.iter().enumerate() {
                    if env.cell_states()[l].is_active() {
                        let h2 = if mean {
                            1.0
                        } else {
                            ChannelModel::rayleigh_power(&mut self.rng)
                        };
                        let load = if self.load_known {
                            env.cell_load()[l]
                        } else {
                            1.0
                        };
                        interference += load * rx * h2;
                    }
                }
                links.gbs_interference_w[s] = interference;
            }
            links.set_positions(ch, env.uav_xy_m());
        }
        let mut powers = vec![self.power_fraction * l.p_max_w; n];
        l.cap_powers(&mut powers);
        for i in 0..n {
            let q = env.uav_xy_m()[i];
            let v = self.knn_actions[i].v_mps;
            self.climbing[i] |= v[0].hypot(v[1]) * dt <= 1.0;
            if let Some(r) = self.memoryless_radius_m {
                let claim = ClaimRule::OBSERVED.claim(&env.view(), i);
                self.climbing[i] = claim.is_some_and(|c| distance_m(q, c.target_xy_m) <= r);
            }
            let mut best = (0, v);
            if self.climbing[i] {
                let links = std::mem::take(&mut self.draws[0]);
                self.see(&links, q);
                self.draws[0] = links;
                best = (self.expected_covered(ch, i, q, &powers), [0.0, 0.0]);
                for speed in [5.0, 10.0, 20.0] {
                    for h in 1..=8u32 {
                        let v = candidate_velocity(h, 8, speed);
                        let to = move_uav(&env.layout.area, q, v, dt);
                        let covered = self.expected_covered(ch, i, to, &powers);
                        if covered > best.0 {
                            best = (covered, v);
                        }
                    }
                }
            }
            actions[i] = Action {
                v_mps: best.1,
                power_w: powers[i],
            };
            let to = move_uav(&env.layout.area, q, best.1, dt);
            for links in &mut self.draws {
                links.set_uav_position(ch, i, to);
            }
        }
    }
}

/// Flies to the cell `observation.claim` would append to o_i (envsim's claim rule).
struct ClaimStart;

impl Policy for ClaimStart {
    fn name(&self) -> &str {
        "claim"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        let v = env.view();
        for (i, a) in actions.iter_mut().enumerate() {
            let q = env.uav_xy_m()[i];
            a.v_mps = ClaimRule::OBSERVED.claim(&v, i).map_or([0.0, 0.0], |c| {
                let t = c.target_xy_m;
                env.limits
                    .clip_velocity([(t[0] - q[0]) / env.dt_s(), (t[1] - q[1]) / env.dt_s()])
            });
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
    for (name, last) in [
        ("Greedy, UAV fading at its mean", false),
        ("Greedy, step t − 1's channel", true),
    ] {
        let mut p = CausalGreedy {
            greedy: Greedy::new(&c),
            last,
            links: Links::default(),
            previous: None,
        };
        line(name, &run(&mut p, &c));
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
    for (name, mean_fading) in [
        ("KNN-Fixed, then a hover-first search at 10 m/s", false),
        ("the same search on the UAV links' mean fading", true),
    ] {
        let mut refined = RefinedKnn {
            knn: KnnFixed::new(&c),
            speed_mps: 10.0,
            levels: c.baselines.greedy_power_levels.clone(),
            knn_actions: Vec::new(),
            mean_fading,
            links: Links::default(),
            coverage: Coverage::default(),
        };
        line(name, &run(&mut refined, &c));
    }
    let five = Some((5, 500.0));
    let memory = (None, true);
    for (name, claim, samples, seen, shadowing_known, (memoryless_radius_m, load_known)) in [
        (
            "KNN-Fixed's centres, then climbing E[coverage]",
            false,
            16,
            None,
            true,
            memory,
        ),
        (
            "the same climb on the mean fading",
            false,
            1,
            None,
            true,
            memory,
        ),
        (
            "the climb counting its 5 nearest users in 500 m",
            false,
            16,
            five,
            true,
            memory,
        ),
        (
            "the climb counting its 10 nearest users in 500 m",
            false,
            16,
            Some((10, 500.0)),
            true,
            memory,
        ),
        (
            "the climb, shadowing unknown",
            false,
            16,
            None,
            false,
            memory,
        ),
        (
            "the claim rule's cell, then the climb",
            true,
            16,
            None,
            true,
            memory,
        ),
        (
            "the claim rule's cell, then the 5-user climb",
            true,
            16,
            five,
            true,
            memory,
        ),
        ("the same, shadowing unknown", true, 16, five, false, memory),
        (
            "the same, loads unknown",
            true,
            16,
            five,
            false,
            (None, false),
        ),
        (
            "the same, no memory: climb within 100 m",
            true,
            16,
            five,
            false,
            (Some(100.0), false),
        ),
        (
            "the same, no memory: climb within 200 m",
            true,
            16,
            five,
            false,
            (Some(200.0), false),
        ),
    ] {
        let start: Box<dyn Policy> = if claim {
            Box::new(ClaimStart)
        } else {
            Box::new(KnnFixed::new(&c))
        };
        let mut climb = ExpectedCoverageClimb {
            start,
            power_fraction: c.baselines.knn_power_fraction,
            samples,
            seen,
            seen_users: Vec::new(),
            shadowing_known,
            unshadowed_rx_w: Vec::new(),
            memoryless_radius_m,
            load_known,
            rng: StreamRng::seed_from_u64(0),
            climbing: Vec::new(),
            cells: Vec::new(),
            knn_actions: Vec::new(),
            draws: Vec::new(),
            coverage: Coverage::default(),
        };
        line(name, &run(&mut climb, &c));
    }
}
