use super::Policy;
use crate::action::{Action, move_uav};
use crate::env::Env;
use crate::radio::{Coverage, Links};
use uavnes_shared::Config;

/// QoS-Aware Greedy: every step the UAVs in turn try hover and `headings` moves at v_max, each
/// at every power level, on the current channel, and keep the one that covers the most users;
/// ties go to the UAV's own progress Σ_{j uncovered} min(1, R_ij/R_req,j), then to lower
/// energy. Myopic, and power- and propulsion-hungry by design. It searches on this step's own
/// channel, fading included, as SCENARIO.md has it.
pub struct Greedy {
    headings: u32,
    power_levels: Vec<f64>,
    links: Links,
    coverage: Coverage,
    powers: Vec<f64>,
    capped: Vec<f64>,
    positions: Vec<[f64; 2]>,
}

impl Greedy {
    pub fn new(c: &Config) -> Self {
        Greedy {
            headings: c.baselines.greedy_headings,
            power_levels: c.baselines.greedy_power_levels.clone(),
            links: Links::default(),
            coverage: Coverage::default(),
            powers: Vec::new(),
            capped: Vec::new(),
            positions: Vec::new(),
        }
    }
}

impl Policy for Greedy {
    fn name(&self) -> &str {
        "greedy"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        self.act_on(env, env.links(), actions);
    }
}

impl Greedy {
    /// The search on `links` in place of this step's own: for probes of what Greedy needs to
    /// know (the lab's `greedy_information`).
    pub fn act_on(&mut self, env: &Env, links: &Links, actions: &mut [Action]) {
        self.links.clone_from(links);
        self.search(env, actions);
    }

    /// Hover and the headings, times the power levels, for each UAV in turn, on `self.links`.
    fn search(&mut self, env: &Env, actions: &mut [Action]) {
        let ch = &env.channel;
        let l = env.limits;
        self.powers.clear();
        self.powers.extend_from_slice(env.uav_power_w());
        self.positions.clear();
        self.positions.extend_from_slice(env.uav_xy_m());
        self.links.set_positions(ch, &self.positions);
        for (i, action) in actions.iter_mut().enumerate() {
            let q = env.uav_xy_m()[i];
            // (covered, progress, −energy), action.
            let mut best: Option<((u32, f64, f64), Action)> = None;
            for h in 0..=self.headings {
                let v = candidate_velocity(h, self.headings, l.v_max_mps);
                let q_new = move_uav(&env.layout.area, q, v, env.dt_s());
                self.links.set_uav_position(ch, i, q_new);
                let speed = v[0].hypot(v[1]);
                for &level in &self.power_levels {
                    self.capped.clone_from(&self.powers);
                    self.capped[i] = level * l.p_max_w;
                    l.cap_powers(&mut self.capped);
                    self.links.evaluate(ch, &self.capped, &mut self.coverage);
                    let covered = self.coverage.total_covered();
                    let mut progress = 0.0;
                    for s in 0..self.links.len() {
                        if !self.coverage.covered[s] {
                            let r = ch.rate_bps(self.links.sinr(ch, &self.capped, s, i));
                            progress += (r / self.links.demand_bps[s]).min(1.0);
                        }
                    }
                    let energy = env.uav_energy.energy_j(speed, self.capped[i]);
                    let key = (covered, progress, -energy);
                    let better = match &best {
                        None => true,
                        Some((b, _)) => key.partial_cmp(b).is_some_and(|o| o.is_gt()),
                    };
                    if better {
                        best = Some((
                            key,
                            Action {
                                v_mps: v,
                                power_w: level * l.p_max_w,
                            },
                        ));
                    }
                }
            }
            let (_, chosen) = best.expect("hover is always a candidate");
            *action = chosen;
            self.powers[i] = chosen.power_w;
            self.positions[i] = move_uav(&env.layout.area, q, chosen.v_mps, env.dt_s());
            self.links.set_uav_position(ch, i, self.positions[i]);
        }
    }
}

/// Greedy's candidate move `h` of `0..=headings`: hover for 0, else `speed_mps` along heading
/// 2π(h − 1)/headings, m/s.
pub fn candidate_velocity(h: u32, headings: u32, speed_mps: f64) -> [f64; 2] {
    if h == 0 {
        return [0.0, 0.0];
    }
    let a = std::f64::consts::TAU * f64::from(h - 1) / f64::from(headings);
    [speed_mps * a.cos(), speed_mps * a.sin()]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each step's UAV-link fading scaled down by a factor 10 on every other user: a channel
    /// no position could tell from the real one.
    fn faded(env: &Env) -> Env {
        let mut other = env.clone();
        let n = other.dims.n_uavs;
        for (k, f) in other.links_mut().fading.iter_mut().enumerate() {
            if (k / n).is_multiple_of(2) {
                *f *= 0.1;
            }
        }
        other
    }

    fn actions(env: &Env, links: Option<&Links>) -> Vec<Action> {
        let mut g = Greedy::new(&Config::default_scenario());
        g.reset(env, 0);
        let mut a = vec![Action::default(); env.dims.n_uavs];
        match links {
            Some(l) => g.act_on(env, l, &mut a),
            None => g.act(env, &mut a),
        }
        a
    }

    /// SCENARIO.md's Greedy searches on this step's own fading, so changing it changes the
    /// moves; searching on other links (`act_on`, the probes' seam) hides it.
    #[test]
    fn greedy_acts_on_the_fading_of_the_step_it_acts_in() {
        let mut env = Env::new(&Config::default_scenario());
        env.reset(7);
        for _ in 0..5 {
            env.step(&vec![Action::default(); env.dims.n_uavs]);
        }
        assert!(
            env.links().len() > 10,
            "the episode needs sleeping-cell users"
        );
        let other = faded(&env);
        assert_ne!(actions(&env, None), actions(&other, None));
        let mut mean = env.links().clone();
        mean.fading.iter_mut().for_each(|f| *f = 1.0);
        assert_eq!(actions(&env, Some(&mean)), actions(&other, Some(&mean)));
    }
}
