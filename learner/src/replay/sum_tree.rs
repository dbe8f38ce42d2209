//! A sum-and-min tree over a fixed number of leaves, in one flat array.
//!
//! Proportional prioritized replay needs two things fast: draw a leaf with probability
//! `leaf / total` (a prefix-sum search) and know the smallest samplable leaf (it gives the
//! largest importance weight, which normalises all weights). Both are O(log n) per update and
//! per query here.
//!
//! Layout: node 1 is the root, node `k` has children `2k` and `2k + 1`, and the leaves sit at
//! `base..base + capacity` where `base` is `capacity` rounded up to a power of two. Padding
//! leaves past `capacity` are 0 in the sum tree and +∞ in the min tree, so they are never found.
//!
//! ## Drift
//!
//! Reverb (and many PER implementations) update internal sums by adding the leaf's delta on the
//! way up, so rounding errors pile up over millions of updates and the root drifts away from
//! Σ leaves; they rebuild the tree periodically to reset it. Here every internal node on the
//! path is *recomputed* from its two children instead — the min tree has to read the sibling
//! anyway, so this costs nothing — which means the internal nodes are always the same
//! deterministic function of the leaves and the error of [`SumTree::total`] stays bounded by
//! the summation depth (≈ log2(n)·ε·total), not by the number of updates.
//!
//! The periodic rebuild is still done, every [`REBUILD_EVERY`] updates, because it bounds how
//! long *any* inconsistency between leaves and internal nodes can survive (a future change that
//! switches to delta updates, an internal node left stale by a bug): it is O(n) every
//! `REBUILD_EVERY` O(log n) updates, i.e. amortised well under one node visit per update.

/// Updates between two full rebuilds of the internal nodes from the leaves. A power of two of
/// the order of the default replay capacity: the rebuild walks every node once, so its amortised
/// cost is about `2·capacity / REBUILD_EVERY` node visits per update.
pub const REBUILD_EVERY: u64 = 1 << 16;

/// See the module docs. Leaves hold non-negative finite values (for PER: `p^α`).
#[derive(Debug, Clone)]
pub struct SumTree {
    capacity: usize,
    /// First leaf node; a power of two ≥ `capacity`.
    base: usize,
    sum: Vec<f64>,
    /// Smallest *positive* leaf of the subtree (+∞ when none): a zero leaf is never drawn, so it
    /// must not define the largest importance weight.
    min: Vec<f64>,
    updates_since_rebuild: u64,
    rebuilds: u64,
}

impl SumTree {
    /// All leaves start at 0 (nothing samplable).
    ///
    /// # Panics
    /// If `capacity` is 0: a tree over no leaves has no root to answer queries with.
    pub fn new(capacity: usize) -> SumTree {
        assert!(capacity > 0, "SumTree capacity must be at least 1");
        let base = capacity.next_power_of_two();
        SumTree {
            capacity,
            base,
            sum: vec![0.0; 2 * base],
            min: vec![f64::INFINITY; 2 * base],
            updates_since_rebuild: 0,
            rebuilds: 0,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Σ leaves (the root).
    pub fn total(&self) -> f64 {
        self.sum[1]
    }

    /// The smallest positive leaf, +∞ when every leaf is 0.
    pub fn min(&self) -> f64 {
        self.min[1]
    }

    /// # Panics
    /// If `i >= capacity`.
    pub fn get(&self, i: usize) -> f64 {
        assert!(
            i < self.capacity,
            "leaf {i} out of range (capacity {})",
            self.capacity
        );
        self.sum[self.base + i]
    }

    /// Sets leaf `i` to `p` and refreshes its ancestors; counts towards the next rebuild.
    ///
    /// `p` must be finite and non-negative (checked in debug builds): callers validate
    /// priorities at their API boundary, where the error can name the offending row.
    ///
    /// # Panics
    /// If `i >= capacity`.
    pub fn set(&mut self, i: usize, p: f64) {
        assert!(
            i < self.capacity,
            "leaf {i} out of range (capacity {})",
            self.capacity
        );
        debug_assert!(p.is_finite() && p >= 0.0, "bad leaf value {p}");
        let mut k = self.base + i;
        self.sum[k] = p;
        self.min[k] = if p > 0.0 { p } else { f64::INFINITY };
        while k > 1 {
            k /= 2;
            self.pull(k);
        }
        self.updates_since_rebuild += 1;
        if self.updates_since_rebuild >= REBUILD_EVERY {
            self.rebuild();
        }
    }

    /// The leaf whose cumulative range `[Σ_{j<i} leaf_j, Σ_{j≤i} leaf_j)` contains `u`.
    ///
    /// `u` outside `[0, total)` (rounding at the top end, mostly) is clamped to the first or
    /// last positive leaf, so the answer is always a leaf with a positive value, never padding.
    /// Returns `None` only when the total is 0.
    pub fn find_prefix(&self, u: f64) -> Option<usize> {
        if self.sum[1].is_nan() || self.sum[1] <= 0.0 {
            return None;
        }
        let mut u = if u > 0.0 { u } else { 0.0 };
        let mut k = 1;
        while k < self.base {
            let left = self.sum[2 * k];
            // Going right into an empty subtree (u ≥ total by rounding) would end on a zero
            // leaf; the node is positive, so the left child is then positive.
            if u < left || self.sum[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                u -= left;
                k = 2 * k + 1;
            }
        }
        Some(k - self.base)
    }

    /// Recomputes every internal node from the leaves.
    pub fn rebuild(&mut self) {
        for k in (1..self.base).rev() {
            self.pull(k);
        }
        self.updates_since_rebuild = 0;
        self.rebuilds += 1;
    }

    /// Full rebuilds done so far (periodic and explicit): exported so tests and metrics can see
    /// that the periodic rebuild really runs.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    pub fn updates_since_rebuild(&self) -> u64 {
        self.updates_since_rebuild
    }

    /// Bytes held by the two node arrays.
    pub fn memory_bytes(&self) -> usize {
        (self.sum.len() + self.min.len()) * std::mem::size_of::<f64>()
    }

    fn pull(&mut self, k: usize) {
        self.sum[k] = self.sum[2 * k] + self.sum[2 * k + 1];
        self.min[k] = self.min[2 * k].min(self.min[2 * k + 1]);
    }

    /// Overwrites one internal node, bypassing the invariants: lets tests inject the drift that
    /// the periodic rebuild exists to remove.
    #[cfg(test)]
    pub(crate) fn corrupt_internal(&mut self, k: usize, sum: f64) {
        assert!((1..self.base).contains(&k));
        self.sum[k] = sum;
    }

    /// Node `k`'s sum (tests).
    #[cfg(test)]
    pub(crate) fn node_sum(&self, k: usize) -> f64 {
        self.sum[k]
    }

    /// Every internal node equals the sum / min of its children, padding is empty.
    #[cfg(test)]
    pub(crate) fn check_invariants(&self) -> Result<(), String> {
        for k in 1..self.base {
            let s = self.sum[2 * k] + self.sum[2 * k + 1];
            if self.sum[k] != s {
                return Err(format!(
                    "sum[{k}] = {} but children sum to {s}",
                    self.sum[k]
                ));
            }
            let m = self.min[2 * k].min(self.min[2 * k + 1]);
            if self.min[k] != m {
                return Err(format!(
                    "min[{k}] = {} but children min is {m}",
                    self.min[k]
                ));
            }
        }
        for k in self.base + self.capacity..2 * self.base {
            if self.sum[k] != 0.0 || self.min[k] != f64::INFINITY {
                return Err(format!("padding leaf {} is not empty", k - self.base));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn reference_min(leaves: &[f64]) -> f64 {
        leaves
            .iter()
            .copied()
            .filter(|&p| p > 0.0)
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn small_tree_by_hand() {
        let mut t = SumTree::new(5);
        assert_eq!(t.total(), 0.0);
        assert_eq!(t.min(), f64::INFINITY);
        assert_eq!(t.find_prefix(0.0), None);
        for (i, p) in [1.0, 2.0, 0.0, 4.0, 3.0].into_iter().enumerate() {
            t.set(i, p);
        }
        assert_eq!(t.total(), 10.0);
        assert_eq!(t.min(), 1.0);
        assert_eq!(t.find_prefix(0.0), Some(0));
        assert_eq!(t.find_prefix(0.999), Some(0));
        assert_eq!(t.find_prefix(1.0), Some(1));
        assert_eq!(t.find_prefix(2.999), Some(1));
        // Leaf 2 is 0: u = 3 belongs to leaf 3.
        assert_eq!(t.find_prefix(3.0), Some(3));
        assert_eq!(t.find_prefix(6.999), Some(3));
        assert_eq!(t.find_prefix(7.0), Some(4));
        // Past the end and negative: clamped to the last / first positive leaf.
        assert_eq!(t.find_prefix(10.0), Some(4));
        assert_eq!(t.find_prefix(1e9), Some(4));
        assert_eq!(t.find_prefix(-1.0), Some(0));
        t.set(4, 0.0);
        assert_eq!(
            t.find_prefix(1e9),
            Some(3),
            "the last positive leaf, not a zero one"
        );
        t.check_invariants().unwrap();
    }

    #[test]
    fn rebuild_runs_periodically_and_removes_injected_drift() {
        let mut t = SumTree::new(8);
        for i in 0..8 {
            t.set(i, 1.0);
        }
        // Node 2 covers leaves 0..4; nothing below it is touched afterwards, so only the
        // rebuild can repair it.
        t.corrupt_internal(2, 4.0 + 1e-3);
        t.set(7, 1.0);
        assert!(t.check_invariants().is_err());
        assert!((t.total() - 8.0).abs() > 1e-4, "the drift reaches the root");
        assert_eq!(t.rebuilds(), 0);
        for _ in 0..REBUILD_EVERY {
            t.set(7, 1.0);
            if t.updates_since_rebuild() == 0 {
                break;
            }
        }
        assert_eq!(
            t.rebuilds(),
            1,
            "exactly one rebuild after REBUILD_EVERY updates"
        );
        t.check_invariants().unwrap();
        assert_eq!(t.node_sum(2), 4.0);
        assert_eq!(t.total(), 8.0);
    }

    #[test]
    fn many_updates_do_not_drift() {
        // Values with long mantissas, updated far more often than REBUILD_EVERY: the root must
        // stay within the tree-summation error of a fresh sum, with no growth over time.
        let n = 1000;
        let mut t = SumTree::new(n);
        let mut leaves = vec![0.0; n];
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for step in 0..(3 * REBUILD_EVERY) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let i = (x % n as u64) as usize;
            let p = (x >> 11) as f64 / (1u64 << 53) as f64 * 1e3 + 1e-6;
            leaves[i] = p;
            t.set(i, p);
            if step % 10_007 == 0 {
                let exact: f64 = leaves.iter().sum();
                assert!((t.total() - exact).abs() <= 1e-12 * exact);
            }
        }
        t.check_invariants().unwrap();
    }

    #[derive(Debug, Clone)]
    enum Op {
        Set(usize, f64),
        Zero(usize),
        Rebuild,
    }

    fn ops(capacity: usize) -> impl Strategy<Value = Vec<Op>> {
        let op = prop_oneof![
            8 => (0..capacity, 0.0f64..1e6).prop_map(|(i, p)| Op::Set(i, p)),
            2 => (0..capacity, 1e-12f64..1e-6).prop_map(|(i, p)| Op::Set(i, p)),
            2 => (0..capacity).prop_map(Op::Zero),
            1 => Just(Op::Rebuild),
        ];
        prop::collection::vec(op, 1..400)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn invariants_hold_under_random_updates(
            (capacity, ops, us) in (1usize..70).prop_flat_map(|c| {
                (Just(c), ops(c), prop::collection::vec(0.0f64..1.0, 1..32))
            })
        ) {
            let mut t = SumTree::new(capacity);
            let mut leaves = vec![0.0; capacity];
            for op in ops {
                match op {
                    Op::Set(i, p) => { leaves[i] = p; t.set(i, p); }
                    Op::Zero(i) => { leaves[i] = 0.0; t.set(i, 0.0); }
                    Op::Rebuild => t.rebuild(),
                }
                prop_assert!(t.check_invariants().is_ok(), "{:?}", t.check_invariants());
            }
            for (i, &p) in leaves.iter().enumerate() {
                prop_assert_eq!(t.get(i), p);
            }
            let exact: f64 = leaves.iter().sum();
            prop_assert!((t.total() - exact).abs() <= 1e-12 * exact.max(1e-300));
            prop_assert_eq!(t.min(), reference_min(&leaves));

            if exact > 0.0 {
                for u in us {
                    let u = u * t.total();
                    let i = t.find_prefix(u).expect("positive total");
                    prop_assert!(i < capacity);
                    prop_assert!(leaves[i] > 0.0, "found a zero leaf {}", i);
                    let lo: f64 = leaves[..i].iter().sum();
                    let hi = lo + leaves[i];
                    // The descent subtracts partial sums in a different order from this
                    // left-to-right reference: allow a few ulps of the total either side.
                    let tol = 1e-12 * exact;
                    prop_assert!(lo - tol <= u && u < hi + tol,
                        "u = {} not in [{}, {}) of leaf {}", u, lo, hi, i);
                }
            } else {
                prop_assert_eq!(t.find_prefix(0.5), None);
            }
        }
    }
}
