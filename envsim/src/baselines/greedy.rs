use super::Policy;
use crate::action::{Action, move_uav};
use crate::env::Env;
use crate::radio::{Coverage, Links};
use uavnes_shared::Config;

/// QoS-Aware Greedy: every step the UAVs in turn try hover and `headings` moves at v_max, each
/// at every power level, on the current channel, and keep the one that covers the most users;
/// ties go to the UAV's own progress Σ_{j uncovered} min(1, R_ij/R_req,j), then to lower
/// energy. Myopic, and power- and propulsion-hungry by design.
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
        let ch = &env.channel;
        let l = env.limits;
        self.links.clone_from(env.links());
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
                let v = if h == 0 {
                    [0.0, 0.0]
                } else {
                    let a = std::f64::consts::TAU * f64::from(h - 1) / f64::from(self.headings);
                    [l.v_max_mps * a.cos(), l.v_max_mps * a.sin()]
                };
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
