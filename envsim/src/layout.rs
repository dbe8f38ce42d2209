//! Hexagonal sites, their sectors (cells), the flight area and the home cell of a user.
//!
//! Coordinates are metres, x east and y north, the centre site at the origin; azimuths are
//! degrees counter-clockwise from +x (`vectors/README.md`, "Geometry").

use uavnes_shared::config;

/// A point or vector on the ground plane, metres.
pub type Xy = [f64; 2];

/// One sector of one site.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub site: usize,
    pub sector: usize,
    pub boresight_deg: f64,
}

/// The axis-aligned rectangle UAVs are clamped to, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Area {
    pub x_lo_m: f64,
    pub x_hi_m: f64,
    pub y_lo_m: f64,
    pub y_hi_m: f64,
}

impl Area {
    pub fn width_m(&self) -> f64 {
        self.x_hi_m - self.x_lo_m
    }
    pub fn height_m(&self) -> f64 {
        self.y_hi_m - self.y_lo_m
    }
    /// Clamps one coordinate at a time, as the vectors do.
    pub fn clamp(&self, p: Xy) -> Xy {
        [
            p[0].clamp(self.x_lo_m, self.x_hi_m),
            p[1].clamp(self.y_lo_m, self.y_hi_m),
        ]
    }
    pub fn contains(&self, p: Xy) -> bool {
        (self.x_lo_m..=self.x_hi_m).contains(&p[0]) && (self.y_lo_m..=self.y_hi_m).contains(&p[1])
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub sites_xy_m: Vec<Xy>,
    /// Cell k = sectors · site + sector.
    pub cells: Vec<Cell>,
    pub area: Area,
    /// max(width, height) / 2: the one scale of x and y in observations.
    pub half_width_m: f64,
}

impl Layout {
    pub fn new(c: &config::Layout) -> Layout {
        let sites_xy_m = hex_sites(c.rings, c.isd_m);
        let cells = sites_xy_m
            .iter()
            .enumerate()
            .flat_map(|(site, _)| {
                c.boresights_deg
                    .iter()
                    .enumerate()
                    .map(move |(sector, &b)| Cell {
                        site,
                        sector,
                        boresight_deg: b,
                    })
            })
            .collect();
        // The sites' bounding box widened by the hexagon circumradius ISD/√3.
        let margin = c.isd_m / 3f64.sqrt();
        let fold = |f: fn(f64, f64) -> f64, init: f64, axis: usize| {
            sites_xy_m.iter().map(|p| p[axis]).fold(init, f)
        };
        let area = Area {
            x_lo_m: fold(f64::min, f64::INFINITY, 0) - margin,
            x_hi_m: fold(f64::max, f64::NEG_INFINITY, 0) + margin,
            y_lo_m: fold(f64::min, f64::INFINITY, 1) - margin,
            y_hi_m: fold(f64::max, f64::NEG_INFINITY, 1) + margin,
        };
        let half_width_m = area.width_m().max(area.height_m()) / 2.0;
        Layout {
            sites_xy_m,
            cells,
            area,
            half_width_m,
        }
    }

    pub fn n_cells(&self) -> usize {
        self.cells.len()
    }

    pub fn sectors_per_site(&self) -> usize {
        self.cells.len() / self.sites_xy_m.len()
    }

    /// The nearest site by horizontal distance (exact ties to the lower index).
    pub fn nearest_site(&self, p: Xy) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (s, q) in self.sites_xy_m.iter().enumerate() {
            let d = distance_m(p, *q);
            if d < best_d {
                best = s;
                best_d = d;
            }
        }
        best
    }

    /// Home cell: the nearest site's sector whose boresight is closest to the user's azimuth
    /// seen from that site (ties to the lower sector).
    pub fn home_cell(&self, p: Xy) -> usize {
        let site = self.nearest_site(p);
        let az = azimuth_deg(self.sites_xy_m[site], p);
        let per_site = self.sectors_per_site();
        let mut best = 0;
        let mut best_off = f64::INFINITY;
        for sector in 0..per_site {
            let off = wrap_deg(az - self.cells[site * per_site + sector].boresight_deg).abs();
            if off < best_off {
                best = sector;
                best_off = off;
            }
        }
        site * per_site + best
    }
}

/// Site positions: the centre, then ring 1 at ISD·(cos 60°k, sin 60°k), k = 0..5
/// (counter-clockwise from east), then outer rings walked the same way.
pub fn hex_sites(rings: u32, isd_m: f64) -> Vec<Xy> {
    let dir = |k: usize| {
        let a = (60.0 * k as f64).to_radians();
        [isd_m * a.cos(), isd_m * a.sin()]
    };
    let mut sites = vec![[0.0, 0.0]];
    for r in 1..=rings as usize {
        // Start at corner 0 of ring r, walk r steps along each of the six edges.
        for corner in 0..6 {
            let c = dir(corner);
            let next = dir((corner + 2) % 6);
            for step in 0..r {
                sites.push([
                    r as f64 * c[0] + step as f64 * next[0],
                    r as f64 * c[1] + step as f64 * next[1],
                ]);
            }
        }
    }
    sites
}

pub fn distance_m(a: Xy, b: Xy) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// atan2(Δy, Δx) in degrees, (−180°, 180°]; atan2(0, 0) = 0.
pub fn azimuth_deg(from: Xy, to: Xy) -> f64 {
    (to[1] - from[1]).atan2(to[0] - from[0]).to_degrees()
}

/// An angle difference wrapped to [−180°, 180°).
pub fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_two_has_nineteen_distinct_sites_at_isd_spacing() {
        let s = hex_sites(2, 500.0);
        assert_eq!(s.len(), 19);
        for (i, a) in s.iter().enumerate() {
            let nearest = s
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, b)| distance_m(*a, *b))
                .fold(f64::INFINITY, f64::min);
            assert!(
                (nearest - 500.0).abs() < 1e-6,
                "site {i} nearest neighbour {nearest}"
            );
        }
    }

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_deg(180.0), -180.0);
        assert_eq!(wrap_deg(-180.0), -180.0);
        assert!((wrap_deg(350.0) + 10.0).abs() < 1e-12);
    }
}
