//! Large-scale gains and small-scale fading of the UAV→user and GBS→user links
//! (paper eqs. 4–7, SCENARIO.md "Channel and radio").

use crate::antenna::SectorAntenna;
use crate::layout::{Xy, azimuth_deg, distance_m, wrap_deg};
use rand::Rng;
use rand_distr::{Distribution, Exp1, StandardNormal};
use uavnes_shared::Config;

/// Speed of light, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

pub fn db_to_lin(db: f64) -> f64 {
    10f64.powf(db / 10.0)
}

pub fn lin_to_db(lin: f64) -> f64 {
    10.0 * lin.log10()
}

pub fn dbm_to_w(dbm: f64) -> f64 {
    db_to_lin(dbm - 30.0)
}

/// β0 = (c / 4πf)², the free-space gain at 1 m (w0 of eq. 6).
pub fn beta0_lin(carrier_hz: f64) -> f64 {
    (SPEED_OF_LIGHT_MPS / (4.0 * std::f64::consts::PI * carrier_hz)).powi(2)
}

/// The constants of the radio model, derived once from the config.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelModel {
    pub altitude_m: f64,
    pub beta0_lin: f64,
    pub pathloss_exponent: f64,
    pub a2g_excess_loss: bool,
    pub los_a: f64,
    pub los_b: f64,
    pub eta_los_db: f64,
    pub eta_nlos_db: f64,
    /// √(K/(1+K)) and √(1/(1+K)) of eq. 7.
    pub rician_los_amp: f64,
    pub rician_nlos_amp: f64,
    pub antenna: SectorAntenna,
    pub bs_height_m: f64,
    pub user_height_m: f64,
    pub gbs_pathloss_intercept_db: f64,
    pub gbs_pathloss_slope_db: f64,
    pub gbs_min_distance_m: f64,
    pub shadowing_sigma_db: f64,
    /// P_BS, W.
    pub gbs_power_w: f64,
    /// B, Hz.
    pub bandwidth_hz: f64,
    /// σ² = N0·B·NF, W.
    pub noise_w: f64,
    pub cell_capacity_mbps: f64,
}

impl ChannelModel {
    pub fn new(c: &Config) -> Self {
        let ch = &c.channel;
        let k = db_to_lin(ch.rician_k_db);
        ChannelModel {
            altitude_m: c.uav.altitude_m,
            beta0_lin: beta0_lin(ch.carrier_hz),
            pathloss_exponent: ch.pathloss_exponent,
            a2g_excess_loss: ch.a2g_excess_loss,
            los_a: ch.los_a,
            los_b: ch.los_b,
            eta_los_db: ch.eta_los_db,
            eta_nlos_db: ch.eta_nlos_db,
            rician_los_amp: (k / (1.0 + k)).sqrt(),
            rician_nlos_amp: (1.0 / (1.0 + k)).sqrt(),
            antenna: SectorAntenna::new(&c.antenna),
            bs_height_m: c.layout.bs_height_m,
            user_height_m: c.layout.user_height_m,
            gbs_pathloss_intercept_db: ch.gbs_pathloss_intercept_db,
            gbs_pathloss_slope_db: ch.gbs_pathloss_slope_db,
            gbs_min_distance_m: ch.gbs_min_distance_m,
            shadowing_sigma_db: ch.shadowing_sigma_db,
            gbs_power_w: dbm_to_w(ch.gbs_power_dbm),
            bandwidth_hz: ch.bandwidth_hz,
            noise_w: dbm_to_w(
                ch.noise_psd_dbm_hz + lin_to_db(ch.bandwidth_hz) + ch.noise_figure_db,
            ),
            cell_capacity_mbps: ch.cell_capacity_mbps,
        }
    }

    /// P_LoS(θ) = 1 / (1 + a·exp(−b(θ − a))), θ the elevation in degrees (Al-Hourani 2014).
    pub fn p_los(&self, elevation_deg: f64) -> f64 {
        1.0 / (1.0 + self.los_a * (-self.los_b * (elevation_deg - self.los_a)).exp())
    }

    /// Mean excess loss η = P_LoS·η_LoS + (1 − P_LoS)·η_NLoS, dB.
    pub fn eta_db(&self, elevation_deg: f64) -> f64 {
        let p = self.p_los(elevation_deg);
        p * self.eta_los_db + (1.0 - p) * self.eta_nlos_db
    }

    /// w = β0·d^−α·10^(−η/10) at a horizontal distance r (eqs. 4 and 6, plus the urban excess
    /// loss unless `a2g_excess_loss = false`). The user's height is ignored: d = √(H² + r²).
    pub fn a2g_gain_lin(&self, ground_distance_m: f64) -> f64 {
        let h = self.altitude_m;
        let d2 = h * h + ground_distance_m * ground_distance_m;
        let path = if self.pathloss_exponent == 2.0 {
            self.beta0_lin / d2
        } else {
            self.beta0_lin * d2.powf(-self.pathloss_exponent / 2.0)
        };
        if !self.a2g_excess_loss {
            return path;
        }
        let elevation_deg = h.atan2(ground_distance_m).to_degrees();
        path * (-self.eta_db(elevation_deg) * std::f64::consts::LN_10 / 10.0).exp()
    }

    /// The GBS distance both the path loss and the vertical pattern use: horizontal, ≥ d_min.
    pub fn gbs_distance_m(&self, site: Xy, user: Xy) -> f64 {
        distance_m(site, user).max(self.gbs_min_distance_m)
    }

    /// Large-scale GBS→user gain, linear, before shadowing, fading and load:
    /// G_ant(φ, θ) − (15.3 + 37.6 log10 d) dB.
    pub fn gbs_gain_lin(&self, site: Xy, boresight_deg: f64, user: Xy) -> f64 {
        let d = self.gbs_distance_m(site, user);
        let off = wrap_deg(azimuth_deg(site, user) - boresight_deg);
        let elevation_deg = (self.bs_height_m - self.user_height_m)
            .atan2(d)
            .to_degrees();
        let pl_db = self.gbs_pathloss_intercept_db + self.gbs_pathloss_slope_db * d.log10();
        db_to_lin(self.antenna.gain_dbi(off, elevation_deg) - pl_db)
    }

    /// |h̃|² of eq. 7 with unit mean: |√(K/(1+K)) + √(1/(1+K))·CN(0,1)|². The LoS phase is
    /// taken as 0: CN(0,1) is circular, so e^{jφ} does not change the distribution.
    pub fn rician_power<R: Rng>(&self, rng: &mut R) -> f64 {
        let x: f64 = StandardNormal.sample(rng);
        let y: f64 = StandardNormal.sample(rng);
        let re = self.rician_los_amp + self.rician_nlos_amp * x * std::f64::consts::FRAC_1_SQRT_2;
        let im = self.rician_nlos_amp * y * std::f64::consts::FRAC_1_SQRT_2;
        re * re + im * im
    }

    /// Rayleigh power |h|² ~ Exp(1) of a GBS link.
    pub fn rayleigh_power<R: Rng>(rng: &mut R) -> f64 {
        Exp1.sample(rng)
    }

    /// Log-normal shadowing factor 10^(−S/10), S ~ N(0, σ²) dB.
    pub fn shadowing_factor<R: Rng>(&self, rng: &mut R) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        db_to_lin(-self.shadowing_sigma_db * z)
    }

    /// Load weight η_ℓ = min(1, demand / capacity) of a cell (Siomina & Yuan 2012).
    pub fn load(&self, demand_mbps: f64) -> f64 {
        (demand_mbps / self.cell_capacity_mbps).min(1.0)
    }

    /// R = B·log2(1 + γ), bit/s (eq. 9).
    pub fn rate_bps(&self, sinr: f64) -> f64 {
        self.bandwidth_hz * sinr.ln_1p() / std::f64::consts::LN_2
    }

    /// The SINR at which [`ChannelModel::rate_bps`] reaches `rate_bps`: 2^(R/B) − 1. A search
    /// that asks "covered?" many times compares SINRs with it instead of taking logarithms.
    pub fn sinr_for_rate(&self, rate_bps: f64) -> f64 {
        (rate_bps * std::f64::consts::LN_2 / self.bandwidth_hz).exp_m1()
    }
}
