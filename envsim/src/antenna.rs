//! The 3GPP sector antenna of a GBS cell (TR 36.814 Table A.2.1.1-2, TR 38.901 Table 7.3-1).

use uavnes_shared::config;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectorAntenna {
    pub peak_gain_dbi: f64,
    pub h3db_deg: f64,
    pub v3db_deg: f64,
    pub tilt_deg: f64,
    pub max_attenuation_db: f64,
}

impl SectorAntenna {
    pub fn new(c: &config::Antenna) -> Self {
        SectorAntenna {
            peak_gain_dbi: c.peak_gain_dbi,
            h3db_deg: c.h3db_deg,
            v3db_deg: c.v3db_deg,
            tilt_deg: c.tilt_deg,
            max_attenuation_db: c.max_attenuation_db,
        }
    }

    /// A_H(φ) attenuation = min(12 (φ/φ3dB)², A_max), dB, φ off boresight in degrees.
    pub fn horizontal_attenuation_db(&self, off_boresight_deg: f64) -> f64 {
        (12.0 * (off_boresight_deg / self.h3db_deg).powi(2)).min(self.max_attenuation_db)
    }

    /// A_V(θ) attenuation = min(12 ((θ − θ_tilt)/θ3dB)², A_max), dB, θ below the horizon.
    pub fn vertical_attenuation_db(&self, elevation_deg: f64) -> f64 {
        (12.0 * ((elevation_deg - self.tilt_deg) / self.v3db_deg).powi(2))
            .min(self.max_attenuation_db)
    }

    /// G = G_peak − min(A_H + A_V, A_max), dBi.
    pub fn gain_dbi(&self, off_boresight_deg: f64, elevation_deg: f64) -> f64 {
        let a = self.horizontal_attenuation_db(off_boresight_deg)
            + self.vertical_attenuation_db(elevation_deg);
        self.peak_gain_dbi - a.min(self.max_attenuation_db)
    }
}
