use super::Policy;
use crate::action::Action;
use crate::cells::CellState;
use crate::env::Env;
use crate::layout::Xy;
use rand::{Rng, SeedableRng};
use uavnes_shared::Config;
use uavnes_shared::streams::StreamRng;

/// KNN-Fixed: k-means++ of the sleeping-cell users (k = min(N, users), best of a few
/// restarts) at episode start and whenever a cell state changes; UAVs matched to centroids by
/// the cheapest assignment fly there at up to v_max and hover at a fixed power.
pub struct KnnFixed {
    restarts: u32,
    power_fraction: f64,
    rng: StreamRng,
    targets: Vec<Option<Xy>>,
    planned_for: Vec<CellState>,
    points: Vec<Xy>,
}

impl KnnFixed {
    pub fn new(c: &Config) -> Self {
        KnnFixed {
            restarts: c.baselines.knn_restarts,
            power_fraction: c.baselines.knn_power_fraction,
            rng: StreamRng::seed_from_u64(0),
            targets: Vec::new(),
            planned_for: Vec::new(),
            points: Vec::new(),
        }
    }

    fn plan(&mut self, env: &Env) {
        self.planned_for.clear();
        self.planned_for.extend_from_slice(env.cell_states());
        self.points.clear();
        self.points.extend(env.links().xy_m.iter().copied());
        let n = env.dims.n_uavs;
        self.targets.clear();
        self.targets.resize(n, None);
        let k = n.min(self.points.len());
        if k == 0 {
            return;
        }
        let mut best: Option<(f64, Vec<Xy>)> = None;
        for _ in 0..self.restarts {
            let centres = kmeans(&self.points, k, &mut self.rng);
            let inertia = inertia(&self.points, &centres);
            if best.as_ref().is_none_or(|(b, _)| inertia < *b) {
                best = Some((inertia, centres));
            }
        }
        let centres = best.expect("at least one restart").1;
        let assignment = cheapest_assignment(env.uav_xy_m(), &centres);
        for (uav, c) in assignment.into_iter().enumerate() {
            self.targets[uav] = c.map(|c| centres[c]);
        }
    }
}

impl Policy for KnnFixed {
    fn name(&self) -> &str {
        "knn"
    }

    fn reset(&mut self, env: &Env, seed: u64) {
        self.rng = StreamRng::seed_from_u64(seed);
        self.plan(env);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        if self.planned_for != env.cell_states() {
            self.plan(env);
        }
        let l = env.limits;
        for (i, a) in actions.iter_mut().enumerate() {
            let q = env.uav_xy_m()[i];
            let v = match self.targets[i] {
                Some(t) => {
                    l.clip_velocity([(t[0] - q[0]) / env.dt_s(), (t[1] - q[1]) / env.dt_s()])
                }
                None => [0.0, 0.0],
            };
            *a = Action {
                v_mps: v,
                power_w: self.power_fraction * l.p_max_w,
            };
        }
    }
}

fn d2(a: Xy, b: Xy) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn nearest(p: Xy, centres: &[Xy]) -> (usize, f64) {
    centres
        .iter()
        .enumerate()
        .map(|(c, q)| (c, d2(p, *q)))
        .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b })
}

fn inertia(points: &[Xy], centres: &[Xy]) -> f64 {
    points.iter().map(|p| nearest(*p, centres).1).sum()
}

/// Lloyd's k-means from a k-means++ seeding (Arthur & Vassilvitskii 2007).
pub fn kmeans(points: &[Xy], k: usize, rng: &mut impl Rng) -> Vec<Xy> {
    let mut centres = vec![points[rng.random_range(0..points.len())]];
    while centres.len() < k {
        let w: Vec<f64> = points.iter().map(|p| nearest(*p, &centres).1).collect();
        let total: f64 = w.iter().sum();
        if total <= 0.0 {
            centres.push(points[rng.random_range(0..points.len())]);
            continue;
        }
        let mut u = rng.random::<f64>() * total;
        let mut pick = points.len() - 1;
        for (j, wj) in w.iter().enumerate() {
            if u < *wj {
                pick = j;
                break;
            }
            u -= wj;
        }
        centres.push(points[pick]);
    }
    let mut assign = vec![0usize; points.len()];
    for _ in 0..50 {
        let mut moved = false;
        for (j, p) in points.iter().enumerate() {
            let c = nearest(*p, &centres).0;
            moved |= c != assign[j];
            assign[j] = c;
        }
        let mut sums = vec![([0.0, 0.0], 0usize); k];
        for (j, p) in points.iter().enumerate() {
            let s = &mut sums[assign[j]];
            s.0[0] += p[0];
            s.0[1] += p[1];
            s.1 += 1;
        }
        for (c, (s, cnt)) in sums.into_iter().enumerate() {
            if cnt > 0 {
                centres[c] = [s[0] / cnt as f64, s[1] / cnt as f64];
            }
        }
        if !moved {
            break;
        }
    }
    centres
}

/// Matches UAVs to centres minimising the total flight distance: exhaustive over
/// permutations for up to 8 UAVs, greedy beyond. UAVs left over (k < N) get `None`.
pub fn cheapest_assignment(uavs: &[Xy], centres: &[Xy]) -> Vec<Option<usize>> {
    let n = uavs.len();
    let k = centres.len();
    let mut result = vec![None; n];
    if n <= 8 {
        let mut perm: Vec<usize> = (0..n).collect();
        let mut best = (f64::INFINITY, perm.clone());
        permute(&mut perm, 0, &mut |p| {
            // p[c] = the UAV that flies to centre c, for c < k.
            let cost: f64 = (0..k).map(|c| d2(uavs[p[c]], centres[c]).sqrt()).sum();
            if cost < best.0 {
                best = (cost, p.to_vec());
            }
        });
        for c in 0..k {
            result[best.1[c]] = Some(c);
        }
    } else {
        let mut free: Vec<usize> = (0..n).collect();
        for (c, centre) in centres.iter().enumerate() {
            let (at, _) = free
                .iter()
                .enumerate()
                .map(|(at, &u)| (at, d2(uavs[u], *centre)))
                .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
            result[free.swap_remove(at)] = Some(c);
        }
    }
    result
}

fn permute(p: &mut [usize], at: usize, f: &mut impl FnMut(&[usize])) {
    if at == p.len() {
        f(p);
        return;
    }
    for i in at..p.len() {
        p.swap(at, i);
        permute(p, at + 1, f);
        p.swap(at, i);
    }
}
