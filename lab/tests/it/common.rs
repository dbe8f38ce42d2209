//! What several lab tests recompute from the environment directly, to check it against.

use uavnes_envsim::Env;
use uavnes_envsim::layout::Xy;

/// A cell with users needing service, recomputed from the users' positions and home cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnservedCell {
    pub cell: usize,
    /// The mean position of those users (m).
    pub centroid_xy_m: Xy,
    pub users: u32,
}

/// Every cell with users needing service, in cell order.
pub fn unserved_cells(env: &Env) -> Vec<UnservedCell> {
    let k = env.cell_states().len();
    let mut sum = vec![[0.0f64; 2]; k];
    let mut n = vec![0u32; k];
    for (j, p) in env.users_xy_m().iter().enumerate() {
        if env.needs_service()[j] {
            let c = env.home_cells()[j];
            sum[c][0] += p[0];
            sum[c][1] += p[1];
            n[c] += 1;
        }
    }
    (0..k)
        .filter(|&c| n[c] > 0)
        .map(|c| UnservedCell {
            cell: c,
            centroid_xy_m: [sum[c][0] / f64::from(n[c]), sum[c][1] / f64::from(n[c])],
            users: n[c],
        })
        .collect()
}
