//! From an action to what the UAVs do: the tanh mapping, the velocity clip (eq. 1), the power
//! limits (eqs. 2–3) and the move with the area clamp. Order as `vectors/README.md` fixes it.

use crate::layout::{Area, Xy};

/// A physical action of one UAV: velocity (m/s) and transmit power (W).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Action {
    pub v_mps: Xy,
    pub power_w: f64,
}

/// The action limits of the fleet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub v_max_mps: f64,
    pub p_max_w: f64,
    /// P^max_Σ of eq. 23 (P1's sum-power constraint; eq. 3 per step), W.
    pub sum_power_cap_w: f64,
}

impl Limits {
    /// v_max, P_max and P^max_Σ = `uav.sum_power_fraction`·N·P_max (eqs. 3 and 23) from the
    /// config.
    pub fn from_config(c: &uavnes_shared::Config) -> Limits {
        Limits {
            v_max_mps: c.uav.v_max_mps,
            p_max_w: c.uav.p_max_w,
            sum_power_cap_w: c.uav.sum_power_fraction * f64::from(c.uav.count) * c.uav.p_max_w,
        }
    }

    /// Actor output a ∈ [−1, 1]³ → a_i = (a_x·v_max, a_y·v_max, (a_P + 1)/2·P_max) (eq. 26),
    /// so 0 ≤ P_i ≤ P_max (eq. 22).
    pub fn from_tanh(&self, a: [f32; 3]) -> Action {
        Action {
            v_mps: [
                f64::from(a[0]) * self.v_max_mps,
                f64::from(a[1]) * self.v_max_mps,
            ],
            power_w: (f64::from(a[2]) + 1.0) / 2.0 * self.p_max_w,
        }
    }

    /// The inverse of [`Limits::from_tanh`] (eq. 26; for recording a baseline's actions).
    pub fn to_tanh(&self, a: &Action) -> [f32; 3] {
        [
            (a.v_mps[0] / self.v_max_mps) as f32,
            (a.v_mps[1] / self.v_max_mps) as f32,
            (2.0 * a.power_w / self.p_max_w - 1.0) as f32,
        ]
    }

    /// ‖v‖ ≤ v_max by scaling with min(1, v_max/‖v‖), direction kept (eqs. 1 and 21;
    /// the paper writes ‖Δv‖ in 21 and no acceleration limit is coded). NaN becomes 0.
    pub fn clip_velocity(&self, v: Xy) -> Xy {
        let v = [finite_or_zero(v[0]), finite_or_zero(v[1])];
        let speed = v[0].hypot(v[1]);
        if speed > self.v_max_mps {
            let s = self.v_max_mps / speed;
            [v[0] * s, v[1] * s]
        } else {
            v
        }
    }

    /// Each P_i into [0, P_max] (eqs. 2 and 22), then all scaled by min(1, cap/ΣP) (eqs. 3 and
    /// 23). Returns the scale factor.
    pub fn cap_powers(&self, powers_w: &mut [f64]) -> f64 {
        for p in powers_w.iter_mut() {
            *p = finite_or_zero(*p).clamp(0.0, self.p_max_w);
        }
        let sum: f64 = powers_w.iter().sum();
        let scale = if sum > self.sum_power_cap_w {
            self.sum_power_cap_w / sum
        } else {
            1.0
        };
        if scale < 1.0 {
            powers_w.iter_mut().for_each(|p| *p *= scale);
        }
        scale
    }
}

/// q(t+1) = clamp(q(t) + v·Δt) per coordinate.
pub fn move_uav(area: &Area, q: Xy, v: Xy, dt_s: f64) -> Xy {
    area.clamp([q[0] + v[0] * dt_s, q[1] + v[1] * dt_s])
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}
