//! UAV energy (paper eqs. 13–16) and GBS power (EARTH model, Auer et al. 2011).

use uavnes_shared::config::{self, Propulsion};

/// Zeng, Xu and Zhang (IEEE TWC 2019), Table I: rotary-wing constants.
mod rotary {
    /// Blade profile power in hover, W.
    pub const P0_W: f64 = 79.856_3;
    /// Induced power in hover, W.
    pub const PI_W: f64 = 88.627_9;
    /// Rotor blade tip speed, m/s.
    pub const U_TIP_MPS: f64 = 120.0;
    /// Mean rotor induced velocity in hover, m/s.
    pub const V0_MPS: f64 = 4.03;
    /// Fuselage drag ratio d0, air density ρ (kg/m³), rotor solidity s, rotor disc area A (m²).
    pub const D0: f64 = 0.6;
    pub const RHO: f64 = 1.225;
    pub const S: f64 = 0.05;
    pub const A_M2: f64 = 0.503;
}

#[derive(Debug, Clone, PartialEq)]
pub struct UavEnergyModel {
    pub propulsion: Propulsion,
    /// α1, W·s²/m².
    pub alpha1: f64,
    /// α2, W·s/m.
    pub alpha2: f64,
    pub dt_s: f64,
    pub v_max_mps: f64,
    pub p_max_w: f64,
}

impl UavEnergyModel {
    pub fn new(c: &config::Config) -> Self {
        UavEnergyModel {
            propulsion: c.uav.propulsion,
            alpha1: c.uav.alpha1,
            alpha2: c.uav.alpha2,
            dt_s: c.episode.dt_s,
            v_max_mps: c.uav.v_max_mps,
            p_max_w: c.uav.p_max_w,
        }
    }

    /// E_prop of one step at speed ‖v‖, J. Quadratic: α1‖v‖² + α2‖v‖ (eq. 14; ‖Δq‖ = ‖v‖Δt
    /// with Δt = 1 s). Rotary wing: Zeng's P(V)·Δt.
    pub fn propulsion_j(&self, speed_mps: f64) -> f64 {
        match self.propulsion {
            Propulsion::Quadratic => self.alpha1 * speed_mps * speed_mps + self.alpha2 * speed_mps,
            Propulsion::RotaryWing => rotary_wing_power_w(speed_mps) * self.dt_s,
        }
    }

    /// E_i = E_prop + P_i·Δt (eqs. 13, 15), J.
    pub fn energy_j(&self, speed_mps: f64, power_w: f64) -> f64 {
        self.propulsion_j(speed_mps) + power_w * self.dt_s
    }

    /// E_max = P_max·Δt + the largest propulsion energy over [0, v_max] (reward normalisation).
    pub fn e_max_j(&self) -> f64 {
        let prop_max = match self.propulsion {
            Propulsion::Quadratic => self.propulsion_j(self.v_max_mps),
            // Zeng's curve dips below hover at moderate speed: take the maximum on a fine grid.
            Propulsion::RotaryWing => (0..=1000)
                .map(|k| self.propulsion_j(self.v_max_mps * k as f64 / 1000.0))
                .fold(0.0, f64::max),
        };
        self.p_max_w * self.dt_s + prop_max
    }
}

/// Zeng et al. 2019, eq. 12: P(V) = P0(1 + 3V²/U²) + Pi(√(1 + V⁴/4v0⁴) − V²/2v0²)^½ + ½d0ρsAV³.
pub fn rotary_wing_power_w(v: f64) -> f64 {
    use rotary::*;
    let blade = P0_W * (1.0 + 3.0 * v * v / (U_TIP_MPS * U_TIP_MPS));
    let v04 = V0_MPS.powi(4);
    let induced =
        PI_W * ((1.0 + v.powi(4) / (4.0 * v04)).sqrt() - v * v / (2.0 * V0_MPS * V0_MPS)).sqrt();
    let parasite = 0.5 * D0 * RHO * S * A_M2 * v.powi(3);
    blade + induced + parasite
}

/// EARTH power of one cell, W: N_TRX·(P0 + Δp·P_out,max·load) while active, N_TRX·P_sleep else.
#[derive(Debug, Clone, PartialEq)]
pub struct GbsPowerModel {
    pub n_trx: f64,
    pub p0_w: f64,
    pub delta_p: f64,
    pub p_out_max_w: f64,
    pub p_sleep_w: f64,
}

impl GbsPowerModel {
    pub fn new(c: &config::GbsPower) -> Self {
        GbsPowerModel {
            n_trx: f64::from(c.n_trx),
            p0_w: c.p0_w,
            delta_p: c.delta_p,
            p_out_max_w: c.p_out_max_w,
            p_sleep_w: c.p_sleep_w,
        }
    }

    pub fn active_w(&self, load: f64) -> f64 {
        self.n_trx * (self.p0_w + self.delta_p * self.p_out_max_w * load)
    }

    pub fn inactive_w(&self) -> f64 {
        self.n_trx * self.p_sleep_w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeng_hover_power_is_168_5_w() {
        assert!((rotary_wing_power_w(0.0) - 168.48).abs() < 0.01);
    }

    #[test]
    fn quadratic_propulsion_matches_zeng_at_20_mps() {
        let c = config::Config::default_scenario();
        let m = UavEnergyModel::new(&c);
        let zeng = rotary_wing_power_w(20.0);
        assert!((m.propulsion_j(20.0) - 179.0).abs() < 1e-9);
        assert!(
            (m.propulsion_j(20.0) - zeng).abs() / zeng < 0.02,
            "zeng {zeng}"
        );
    }
}
