//! How a policy flies, beside what it scores: whether its UAVs settle (hover fraction, mean
//! speed) and whether they split the work (how often two UAVs serve the same cell). These make
//! "never settles" and "no assignment" visible in an evaluation.

use crate::env::Env;
use crate::layout::Xy;

/// A UAV-step whose displacement is below this speed counts as hovering, m/s.
pub const HOVER_SPEED_MPS: f64 = 0.5;

/// One episode's behaviour counts.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Behaviour {
    /// UAV-steps (N per step).
    pub uav_steps: u32,
    /// UAV-steps that moved less than [`HOVER_SPEED_MPS`]·Δt.
    pub hover_steps: u32,
    /// Σ over UAV-steps of ‖q(t + 1) − q(t)‖ / Δt, m/s.
    pub speed_sum_mps: f64,
    /// Steps.
    pub steps: u32,
    /// Steps on which two UAVs that cover users have the same main cell: the home cell of
    /// most of the users each covers (ties to the lower cell).
    pub shared_cell_steps: u32,
}

impl Behaviour {
    pub fn hover_fraction(&self) -> f64 {
        ratio(f64::from(self.hover_steps), f64::from(self.uav_steps))
    }

    pub fn mean_speed_mps(&self) -> f64 {
        ratio(self.speed_sum_mps, f64::from(self.uav_steps))
    }

    pub fn shared_cell_fraction(&self) -> f64 {
        ratio(f64::from(self.shared_cell_steps), f64::from(self.steps))
    }

    /// The counts of several episodes together.
    pub fn total(episodes: &[Behaviour]) -> Behaviour {
        episodes
            .iter()
            .fold(Behaviour::default(), |a, b| Behaviour {
                uav_steps: a.uav_steps + b.uav_steps,
                hover_steps: a.hover_steps + b.hover_steps,
                speed_sum_mps: a.speed_sum_mps + b.speed_sum_mps,
                steps: a.steps + b.steps,
                shared_cell_steps: a.shared_cell_steps + b.shared_cell_steps,
            })
    }
}

/// n / d; NaN when d is 0.
fn ratio(n: f64, d: f64) -> f64 {
    if d > 0.0 { n / d } else { f64::NAN }
}

/// Counts [`Behaviour`] around each `env.step`: `before` just before it, `after` just after.
#[derive(Debug, Default)]
pub struct BehaviourTracker {
    /// UAV positions before the step.
    xy_m: Vec<Xy>,
    /// Sleeping-cell users of the step, in the order of `env.coverage()`.
    users: Vec<u32>,
    /// Per UAV and cell: covered users of that home cell (N × K).
    per_cell: Vec<u32>,
    /// Per UAV: its main cell, if it covers anybody.
    main_cell: Vec<Option<usize>>,
    pub counts: Behaviour,
}

impl BehaviourTracker {
    pub fn reset(&mut self) {
        self.counts = Behaviour::default();
    }

    pub fn before(&mut self, env: &Env) {
        self.xy_m.clear();
        self.xy_m.extend_from_slice(env.uav_xy_m());
        self.users.clear();
        self.users.extend_from_slice(&env.links().users);
    }

    pub fn after(&mut self, env: &Env) {
        let dt_s = env.dt_s();
        for (a, b) in self.xy_m.iter().zip(env.uav_xy_m()) {
            let speed = (b[0] - a[0]).hypot(b[1] - a[1]) / dt_s;
            self.counts.uav_steps += 1;
            self.counts.hover_steps += u32::from(speed < HOVER_SPEED_MPS);
            self.counts.speed_sum_mps += speed;
        }
        self.counts.steps += 1;
        let n = self.xy_m.len();
        let k = env.cell_states().len();
        self.per_cell.clear();
        self.per_cell.resize(n * k, 0);
        let coverage = env.coverage();
        debug_assert_eq!(coverage.covered.len(), self.users.len());
        for ((&u, &covered), &uav) in self
            .users
            .iter()
            .zip(&coverage.covered)
            .zip(&coverage.uav_of)
        {
            if covered {
                self.per_cell[usize::from(uav) * k + env.home_cells()[u as usize]] += 1;
            }
        }
        self.main_cell.clear();
        self.main_cell
            .extend(self.per_cell.chunks_exact(k).map(main_cell));
        let shared = (0..n).any(|i| {
            self.main_cell[i].is_some() && self.main_cell[i + 1..].contains(&self.main_cell[i])
        });
        self.counts.shared_cell_steps += u32::from(shared);
    }
}

/// The cell of most covered users (the lower on ties); None when none is covered.
fn main_cell(per_cell: &[u32]) -> Option<usize> {
    let (best, &count) = per_cell.iter().enumerate().rev().max_by_key(|&(_, c)| *c)?;
    (count > 0).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_main_cell_is_the_one_of_most_users_and_the_lower_on_ties() {
        assert_eq!(main_cell(&[0, 2, 1]), Some(1));
        assert_eq!(main_cell(&[3, 1, 3]), Some(0));
        assert_eq!(main_cell(&[0, 0, 0]), None);
    }

    #[test]
    fn fractions_of_nothing_are_nan() {
        let b = Behaviour::default();
        assert!(b.hover_fraction().is_nan() && b.mean_speed_mps().is_nan());
        assert!(b.shared_cell_fraction().is_nan());
    }
}
