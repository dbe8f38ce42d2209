//! Where the M users stand: a share in Gaussian hotspots, the rest uniform over the area.

use crate::layout::{Area, Xy};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use uavnes_shared::config;

/// Draws user positions into `out` (cleared first). Hotspot centres are uniform in the area
/// shrunk by 2σ, so hotspots lie inside it; hotspot users are clamped to the area.
pub fn place_users<R: Rng>(c: &config::Users, area: &Area, rng: &mut R, out: &mut Vec<Xy>) {
    out.clear();
    let m = c.count as usize;
    let n_hot = if c.hotspots == 0 {
        0
    } else {
        (c.hotspot_fraction * m as f64).round() as usize
    };
    let margin = (2.0 * c.hotspot_sigma_m).min(area.width_m().min(area.height_m()) / 4.0);
    let centres: Vec<Xy> = (0..c.hotspots)
        .map(|_| {
            [
                rng.random_range(area.x_lo_m + margin..=area.x_hi_m - margin),
                rng.random_range(area.y_lo_m + margin..=area.y_hi_m - margin),
            ]
        })
        .collect();
    for j in 0..m {
        let p = if j < n_hot {
            let c0 = centres[j % centres.len()];
            let dx: f64 = StandardNormal.sample(rng);
            let dy: f64 = StandardNormal.sample(rng);
            area.clamp([
                c0[0] + c.hotspot_sigma_m * dx,
                c0[1] + c.hotspot_sigma_m * dy,
            ])
        } else {
            uniform_in(area, rng)
        };
        out.push(p);
    }
}

pub fn uniform_in<R: Rng>(area: &Area, rng: &mut R) -> Xy {
    [
        rng.random_range(area.x_lo_m..=area.x_hi_m),
        rng.random_range(area.y_lo_m..=area.y_hi_m),
    ]
}
