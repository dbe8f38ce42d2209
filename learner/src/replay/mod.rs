//! Prioritized experience replay: a ring of flat rows ([`Ring`]) and a sum/min tree
//! ([`SumTree`]), combined into proportional PER (Schaul et al., 2016) with Reverb-like
//! semantics.
//!
//! # Contract
//!
//! - **Storage.** A row is one joint transition in the `RowLayout` of `uavnes_shared::transition`,
//!   `row_len` f32 values. Rows live in one preallocated `capacity × row_len` buffer; inserting
//!   past capacity overwrites the oldest row (FIFO, Reverb's `Fifo` remover). Memory is the rows'
//!   bytes plus `2 × 2 × next_pow2(capacity) × 8` bytes of tree ([`Replay::memory_bytes`]); at
//!   the default 65 536 × 284 that is 74 448 896 B (71.0 MiB) of rows and 2 MiB of tree.
//! - **Keys.** Every inserted row gets a key: its insertion number, 0, 1, 2, … It lives in slot
//!   `key % capacity`, and `key / capacity` is that slot's generation. A key stays valid until
//!   `capacity` more rows have been inserted, i.e. until its slot is overwritten.
//! - **New rows** enter at the largest priority ever applied (1.0 before the first update), so
//!   every row is likely to be replayed at least once before its TD error is known.
//! - **Priorities** are what the caller computed, `|δ| + ε` (see [`Replay::epsilon`]); the tree
//!   stores `p^α`. Zero is allowed (the row is then never drawn); NaN, ±∞ and negative values are
//!   rejected and a rejected batch changes nothing (all entries are checked before any applies).
//! - **Sampling** draws with replacement, stratified: the total is split into
//!   `batch` equal segments and one uniform point is drawn in each, which keeps each row's
//!   marginal probability `P(i) = p_i^α / Σ_j p_j^α` but lowers the batch's variance. Importance
//!   weights are `w_i = (len·P(i))^−β / max_j (len·P(j))^−β` where the max runs over every stored
//!   row (via the min tree), so weights are ≤ 1 and comparable across batches.
//! - **Stale keys.** If a sampled row is overwritten before its priority update arrives, the
//!   update for that key is skipped and counted ([`Replay::stale_updates`]), rather than being
//!   applied to the unrelated row that now occupies the slot (what Reverb would do with a reused
//!   key). Duplicate keys in one update apply in order, so the last one wins.
//! - The replay never sleeps or locks; pacing inserts against samples is the rate limiter's job
//!   (`crate::rate_limiter`).

pub mod ring;
pub mod sum_tree;

pub use ring::Ring;
pub use sum_tree::{REBUILD_EVERY, SumTree};

use std::ops::Range;
use uavnes_shared::config;

/// A row's insertion number; see the module contract.
pub type Key = u64;

/// Why a replay call was refused. Each refusal leaves the replay unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("{values} values are not a whole number of {row_len}-value rows")]
    RaggedRows { values: usize, row_len: usize },
    #[error("cannot sample from an empty replay")]
    Empty,
    #[error("every stored row has priority 0, so none can be drawn")]
    ZeroTotalPriority,
    #[error("β = {0} is not a finite, non-negative exponent")]
    InvalidBeta(f64),
    #[error("{keys} keys but {priorities} priorities")]
    LengthMismatch { keys: usize, priorities: usize },
    #[error("priority {value} at index {index} (key {key}) is not finite and non-negative")]
    InvalidPriority { index: usize, key: Key, value: f64 },
    #[error("key {key} at index {index} was never handed out ({inserted} rows inserted so far)")]
    UnknownKey {
        index: usize,
        key: Key,
        inserted: u64,
    },
}

/// One sampled batch. Reused across calls: `sample` resizes the vectors in place, so a batch
/// kept by the caller stops allocating after the first call of a given size.
#[derive(Debug, Clone, Default)]
pub struct SampleBatch {
    /// Slots, for [`Replay::row`] and [`Replay::priority`].
    pub indices: Vec<usize>,
    /// Keys, for [`Replay::update_priorities`].
    pub keys: Vec<Key>,
    /// P(i) of each draw.
    pub probabilities: Vec<f64>,
    /// Normalised importance weights, ≤ 1.
    pub weights: Vec<f32>,
    /// The drawn rows, `len() × row_len` values, in draw order.
    pub rows: Vec<f32>,
}

impl SampleBatch {
    /// A batch with room for `batch` rows of `row_len`, so that even the first `sample` does not
    /// allocate.
    pub fn with_capacity(batch: usize, row_len: usize) -> SampleBatch {
        SampleBatch {
            indices: Vec::with_capacity(batch),
            keys: Vec::with_capacity(batch),
            probabilities: Vec::with_capacity(batch),
            weights: Vec::with_capacity(batch),
            rows: Vec::with_capacity(batch * row_len),
        }
    }

    pub fn len(&self) -> usize {
        self.indices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    fn resize(&mut self, batch: usize, row_len: usize) {
        self.indices.resize(batch, 0);
        self.keys.resize(batch, 0);
        self.probabilities.resize(batch, 0.0);
        self.weights.resize(batch, 0.0);
        self.rows.resize(batch * row_len, 0.0);
    }
}

/// Proportional prioritized replay; see the module contract.
#[derive(Debug, Clone)]
pub struct Replay {
    ring: Ring,
    tree: SumTree,
    alpha: f64,
    beta_start: f64,
    beta_end: f64,
    epsilon: f64,
    /// Largest raw priority applied so far (before α); new rows get it.
    max_priority: f64,
    /// `max_priority^α`, cached because every inserted row needs it.
    max_leaf: f64,
    inserted: u64,
    rows_sampled: u64,
    stale_updates: u64,
}

impl Replay {
    /// `cfg` is assumed validated by `uavnes_shared::config` (capacity ≥ 1, α and β in [0, 1]).
    ///
    /// # Panics
    /// If `cfg.capacity` or `row_len` is 0, or the buffer size overflows `usize`.
    pub fn new(row_len: usize, cfg: &config::Replay) -> Replay {
        let capacity = cfg.capacity as usize;
        Replay {
            ring: Ring::new(capacity, row_len),
            tree: SumTree::new(capacity),
            alpha: cfg.alpha,
            beta_start: cfg.beta_start,
            beta_end: cfg.beta_end,
            epsilon: cfg.epsilon,
            max_priority: 1.0,
            max_leaf: 1.0,
            inserted: 0,
            rows_sampled: 0,
            stale_updates: 0,
        }
    }

    /// Appends `rows` (any whole number of rows, back to back) at the current max priority and
    /// returns their keys. If more than `capacity` rows come at once, only the last `capacity`
    /// are kept, as if they had been inserted one by one.
    pub fn insert(&mut self, rows: &[f32]) -> Result<Range<Key>, ReplayError> {
        let row_len = self.ring.row_len();
        if !rows.len().is_multiple_of(row_len) {
            return Err(ReplayError::RaggedRows {
                values: rows.len(),
                row_len,
            });
        }
        let n = rows.len() / row_len;
        let capacity = self.ring.capacity();
        // Whole laps that would be overwritten within this call are skipped; skipping whole laps
        // keeps `key % capacity == slot`.
        let skip = n.saturating_sub(capacity) / capacity * capacity;
        let first = self.inserted;
        self.inserted += skip as u64;
        for row in rows.chunks_exact(row_len).skip(skip) {
            let slot = self.ring.push(row);
            debug_assert_eq!(slot as u64, self.inserted % capacity as u64);
            self.tree.set(slot, self.max_leaf);
            self.inserted += 1;
        }
        Ok(first..self.inserted)
    }

    pub fn len(&self) -> usize {
        self.ring.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.ring.capacity()
    }

    pub fn row_len(&self) -> usize {
        self.ring.row_len()
    }

    /// The row in `slot`.
    ///
    /// # Panics
    /// If `slot >= len()`.
    pub fn row(&self, slot: usize) -> &[f32] {
        self.ring.row(slot)
    }

    /// The key of the row now in `slot`.
    ///
    /// # Panics
    /// If `slot >= len()`.
    pub fn key_of(&self, slot: usize) -> Key {
        assert!(
            slot < self.len(),
            "slot {slot} is empty (len {})",
            self.len()
        );
        let cap = self.capacity() as u64;
        let last = self.inserted - 1;
        last - (last % cap + cap - slot as u64) % cap
    }

    /// The slot of a key that is still stored, `None` once overwritten (or never inserted).
    pub fn slot_of(&self, key: Key) -> Option<usize> {
        let live = self.inserted - self.len() as u64..self.inserted;
        live.contains(&key)
            .then(|| (key % self.capacity() as u64) as usize)
    }

    /// Draws `batch` rows into `out` (see the module contract for the distribution and weights).
    /// `&mut self` only for the sampled-rows counter; the stored rows and priorities are not
    /// touched.
    pub fn sample<R: rand::Rng + ?Sized>(
        &mut self,
        batch: usize,
        beta: f64,
        rng: &mut R,
        out: &mut SampleBatch,
    ) -> Result<(), ReplayError> {
        let len = self.len();
        if len == 0 {
            return Err(ReplayError::Empty);
        }
        if !(beta.is_finite() && beta >= 0.0) {
            return Err(ReplayError::InvalidBeta(beta));
        }
        let total = self.tree.total();
        if total.is_nan() || total <= 0.0 {
            return Err(ReplayError::ZeroTotalPriority);
        }
        let row_len = self.row_len();
        out.resize(batch, row_len);
        let min = self.tree.min();
        let segment = total / batch as f64;
        for k in 0..batch {
            let u = (k as f64 + rng.random::<f64>()) * segment;
            // Total > 0, so the tree always finds a positive leaf.
            let slot = self
                .tree
                .find_prefix(u)
                .ok_or(ReplayError::ZeroTotalPriority)?;
            let leaf = self.tree.get(slot);
            out.indices[k] = slot;
            out.probabilities[k] = leaf / total;
            // (len·P_i)^−β / (len·P_min)^−β = (leaf_i / leaf_min)^−β.
            out.weights[k] = (leaf / min).powf(-beta) as f32;
        }
        for k in 0..batch {
            let slot = out.indices[k];
            out.keys[k] = self.key_of(slot);
            out.rows[k * row_len..(k + 1) * row_len].copy_from_slice(self.ring.row(slot));
        }
        self.rows_sampled += batch as u64;
        Ok(())
    }

    /// Sets the priorities (`|δ| + ε`, before α) of the rows with these keys. Keys whose rows
    /// were overwritten since they were sampled are skipped and counted; see the module contract.
    pub fn update_priorities(
        &mut self,
        keys: &[Key],
        priorities: &[f64],
    ) -> Result<(), ReplayError> {
        if keys.len() != priorities.len() {
            return Err(ReplayError::LengthMismatch {
                keys: keys.len(),
                priorities: priorities.len(),
            });
        }
        for (index, (&key, &value)) in keys.iter().zip(priorities).enumerate() {
            // With α > 1 a huge finite priority could still overflow once raised to α.
            let ok = value.is_finite()
                && value >= 0.0
                && (self.alpha <= 1.0 || value.powf(self.alpha).is_finite());
            if !ok {
                return Err(ReplayError::InvalidPriority { index, key, value });
            }
            if key >= self.inserted {
                return Err(ReplayError::UnknownKey {
                    index,
                    key,
                    inserted: self.inserted,
                });
            }
        }
        for (&key, &value) in keys.iter().zip(priorities) {
            let Some(slot) = self.slot_of(key) else {
                self.stale_updates += 1;
                continue;
            };
            self.tree.set(slot, value.powf(self.alpha));
            if value > self.max_priority {
                self.max_priority = value;
                self.max_leaf = value.powf(self.alpha);
            }
        }
        Ok(())
    }

    /// β after `progress` ∈ [0, 1] of training, linear from `beta_start` to `beta_end`;
    /// `progress` outside is clamped (NaN counts as 0), so callers can pass a raw ratio.
    pub fn beta_at(&self, progress: f64) -> f64 {
        let t = if progress.is_nan() {
            0.0
        } else {
            progress.clamp(0.0, 1.0)
        };
        self.beta_start + (self.beta_end - self.beta_start) * t
    }

    /// `p^α` of the row in `slot` (what the tree holds).
    ///
    /// # Panics
    /// If `slot >= capacity()`.
    pub fn priority(&self, slot: usize) -> f64 {
        self.tree.get(slot)
    }

    /// Σ p^α over the stored rows.
    pub fn total_priority(&self) -> f64 {
        self.tree.total()
    }

    /// The raw priority new rows enter at.
    pub fn max_priority(&self) -> f64 {
        self.max_priority
    }

    /// ε from the config, for callers forming `|δ| + ε`.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Rows inserted so far (including overwritten ones); also the next key.
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Rows handed out by `sample` so far.
    pub fn rows_sampled(&self) -> u64 {
        self.rows_sampled
    }

    /// Priority updates skipped because their row had been overwritten.
    pub fn stale_updates(&self) -> u64 {
        self.stale_updates
    }

    /// The priority tree, read-only (rebuild counters for metrics).
    pub fn tree(&self) -> &SumTree {
        &self.tree
    }

    /// Bytes held: the row buffer plus the tree (the fixed-size struct itself aside).
    pub fn memory_bytes(&self) -> usize {
        self.ring.memory_bytes() + self.tree.memory_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn cfg(capacity: u32, alpha: f64) -> config::Replay {
        config::Replay {
            capacity,
            alpha,
            beta_start: 0.4,
            beta_end: 1.0,
            beta_episodes: 25_000,
            epsilon: 1e-6,
        }
    }

    fn rng() -> Xoshiro256PlusPlus {
        Xoshiro256PlusPlus::seed_from_u64(0x5eed_2016)
    }

    /// Rows `[k, k + 0.5]` for k in `range`, back to back.
    fn rows(range: Range<u32>) -> Vec<f32> {
        range.flat_map(|k| [k as f32, k as f32 + 0.5]).collect()
    }

    /// Inserts `n` two-value rows and sets the priority of key k to `prio(k)`.
    fn filled(n: u32, alpha: f64, prio: impl Fn(u64) -> f64) -> Replay {
        let mut r = Replay::new(2, &cfg(n, alpha));
        let keys: Vec<Key> = r.insert(&rows(0..n)).unwrap().collect();
        let p: Vec<f64> = keys.iter().map(|&k| prio(k)).collect();
        r.update_priorities(&keys, &p).unwrap();
        r
    }

    /// Pearson χ² of `counts` against `expected_p` (summing to 1).
    fn chi_square(counts: &[u64], expected_p: &[f64]) -> f64 {
        let n: u64 = counts.iter().sum();
        counts
            .iter()
            .zip(expected_p)
            .map(|(&c, &p)| {
                let e = p * n as f64;
                (c as f64 - e).powi(2) / e
            })
            .sum()
    }

    /// χ²(df = 15) upper critical value at p = 0.001.
    const CHI2_15_P001: f64 = 37.697;

    #[test]
    fn ragged_insert_is_refused_and_changes_nothing() {
        let mut r = Replay::new(3, &cfg(4, 0.6));
        assert_eq!(
            r.insert(&[1.0; 7]),
            Err(ReplayError::RaggedRows {
                values: 7,
                row_len: 3
            })
        );
        assert!(r.is_empty());
        assert_eq!(r.inserted(), 0);
        assert_eq!(r.insert(&[]), Ok(0..0));
    }

    #[test]
    fn ring_overwrites_oldest_and_new_rows_enter_at_max_priority() {
        let alpha = 0.5;
        let mut r = Replay::new(2, &cfg(4, alpha));
        assert_eq!(r.insert(&rows(0..3)).unwrap(), 0..3);
        for s in 0..3 {
            assert_eq!(r.priority(s), 1.0, "max priority is 1 before any update");
        }
        r.update_priorities(&[0, 1, 2], &[9.0, 0.25, 4.0]).unwrap();
        assert_eq!(r.max_priority(), 9.0);
        // A lower update later does not lower the running max.
        r.update_priorities(&[0], &[0.5]).unwrap();
        assert_eq!(r.max_priority(), 9.0);

        assert_eq!(r.insert(&rows(3..6)).unwrap(), 3..6);
        assert_eq!(r.len(), 4);
        // Keys 3, 4, 5 went to slots 3, 0, 1: key 0 and key 1 are gone, key 2 stays.
        assert_eq!(r.row(3), &[3.0, 3.5]);
        assert_eq!(r.row(0), &[4.0, 4.5]);
        assert_eq!(r.row(1), &[5.0, 5.5]);
        assert_eq!(r.row(2), &[2.0, 2.5]);
        assert_eq!(
            [r.key_of(0), r.key_of(1), r.key_of(2), r.key_of(3)],
            [4, 5, 2, 3]
        );
        assert_eq!(r.slot_of(0), None);
        assert_eq!(r.slot_of(2), Some(2));
        assert_eq!(r.slot_of(5), Some(1));
        assert_eq!(r.slot_of(6), None);
        for s in [3, 0, 1] {
            assert_eq!(r.priority(s), 9f64.powf(alpha), "new rows at max^α");
        }
        assert_eq!(r.priority(2), 2.0, "4^0.5 kept");
        let total = 3.0 * 3.0 + 2.0;
        assert!((r.total_priority() - total).abs() < 1e-12);
    }

    #[test]
    fn oversized_insert_keeps_the_last_capacity_rows() {
        let mut r = Replay::new(2, &cfg(3, 0.6));
        r.insert(&rows(0..2)).unwrap();
        assert_eq!(r.insert(&rows(2..10)).unwrap(), 2..10);
        let mut stored: Vec<(Key, f32)> = (0..3).map(|s| (r.key_of(s), r.row(s)[0])).collect();
        stored.sort_by_key(|&(k, _)| k);
        assert_eq!(stored, [(7, 7.0), (8, 8.0), (9, 9.0)]);
        for key in 7..10 {
            assert_eq!(r.row(r.slot_of(key).unwrap())[0], key as f32);
        }
    }

    #[test]
    fn sampling_frequencies_match_p_alpha_chi_square() {
        let n = 16;
        let alpha = 0.6;
        let prio = |k: u64| (k + 1) as f64;
        let mut r = filled(n, alpha, prio);
        let mut out = SampleBatch::default();
        let mut g = rng();
        let mut counts = vec![0u64; n as usize];
        for _ in 0..50_000 {
            r.sample(8, 0.4, &mut g, &mut out).unwrap();
            for (k, &slot) in out.indices.iter().enumerate() {
                counts[slot] += 1;
                assert_eq!(out.keys[k], slot as u64, "no overwrite, so key = slot");
                assert_eq!(&out.rows[2 * k..2 * k + 2], r.row(slot));
            }
        }
        let model = |a: f64| -> Vec<f64> {
            let w: Vec<f64> = (0..n as u64).map(|k| prio(k).powf(a)).collect();
            let s: f64 = w.iter().sum();
            w.iter().map(|x| x / s).collect()
        };
        let chi2 = chi_square(&counts, &model(alpha));
        assert!(chi2 < CHI2_15_P001, "χ² = {chi2} against p^α/Σp^α");
        // The same counts must reject a wrong α and an off-by-one in the leaf search, or the
        // test above would prove nothing.
        assert!(chi_square(&counts, &model(1.0)) > 10.0 * CHI2_15_P001);
        assert!(chi_square(&counts, &model(0.5)) > CHI2_15_P001);
        let mut shifted = model(alpha);
        shifted.rotate_right(1);
        assert!(chi_square(&counts, &shifted) > 10.0 * CHI2_15_P001);
    }

    #[test]
    fn stratified_draws_one_per_segment() {
        // Four equal priorities and a batch of four: segment k is exactly slot k's range.
        let mut r = filled(4, 0.6, |_| 2.0);
        let mut out = SampleBatch::default();
        let mut g = rng();
        for _ in 0..1000 {
            r.sample(4, 0.5, &mut g, &mut out).unwrap();
            assert_eq!(out.indices, [0, 1, 2, 3]);
        }
    }

    #[test]
    fn probabilities_and_weights_match_the_formula() {
        let n = 10u32;
        let alpha = 0.7;
        let prio = |k: u64| 0.1 + (k * k) as f64;
        let mut r = filled(n, alpha, prio);
        // Computed here from the raw priorities, independently of the tree.
        let pa: Vec<f64> = (0..n as u64).map(|k| prio(k).powf(alpha)).collect();
        let sum: f64 = pa.iter().sum();
        let p: Vec<f64> = pa.iter().map(|x| x / sum).collect();
        let mut out = SampleBatch::default();
        let mut g = rng();
        for beta in [0.0, 0.4, 0.77, 1.0] {
            let w: Vec<f64> = p.iter().map(|&pi| (n as f64 * pi).powf(-beta)).collect();
            let w_max = w.iter().copied().fold(0.0, f64::max);
            r.sample(64, beta, &mut g, &mut out).unwrap();
            for (k, &slot) in out.indices.iter().enumerate() {
                assert!((out.probabilities[k] - p[slot]).abs() <= 1e-12 * p[slot]);
                let want = w[slot] / w_max;
                let got = f64::from(out.weights[k]);
                assert!(
                    (got - want).abs() <= 1e-6 * want,
                    "β {beta} slot {slot}: {got} vs {want}"
                );
                assert!(got <= 1.0);
            }
        }
        // The lowest-priority row carries the largest weight, exactly 1.
        let w0 = (0..500)
            .find_map(|_| {
                r.sample(64, 1.0, &mut g, &mut out).unwrap();
                out.indices
                    .iter()
                    .position(|&s| s == 0)
                    .map(|k| out.weights[k])
            })
            .expect("slot 0 is drawn sometimes");
        assert_eq!(w0, 1.0);
    }

    #[test]
    fn bad_priorities_are_rejected_and_nothing_applies() {
        let mut r = filled(8, 0.6, |k| 1.0 + k as f64);
        let before: Vec<f64> = (0..8).map(|s| r.priority(s)).collect();
        let (total, max) = (r.total_priority(), r.max_priority());
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1e-9] {
            // Valid entries before and after the bad one, including a new max.
            let err = r
                .update_priorities(&[0, 1, 2, 3], &[50.0, 3.0, bad, 7.0])
                .unwrap_err();
            match err {
                ReplayError::InvalidPriority { index, key, value } => {
                    assert_eq!((index, key), (2, 2));
                    assert!(value.to_bits() == bad.to_bits());
                }
                e => panic!("unexpected {e:?}"),
            }
            assert!(err.to_string().contains("index 2"), "{err}");
            let after: Vec<f64> = (0..8).map(|s| r.priority(s)).collect();
            assert_eq!(after, before);
            assert_eq!(r.total_priority(), total);
            assert_eq!(r.max_priority(), max);
        }
        assert_eq!(
            r.update_priorities(&[0, 99], &[1.0, 1.0]),
            Err(ReplayError::UnknownKey {
                index: 1,
                key: 99,
                inserted: 8
            })
        );
        assert_eq!(
            r.update_priorities(&[0, 1], &[1.0]),
            Err(ReplayError::LengthMismatch {
                keys: 2,
                priorities: 1
            })
        );
        assert_eq!((0..8).map(|s| r.priority(s)).collect::<Vec<_>>(), before);
        // Zero is a valid priority: the row just stops being drawn.
        r.update_priorities(&[3], &[0.0]).unwrap();
        assert_eq!(r.priority(3), 0.0);
    }

    #[test]
    fn stale_keys_are_skipped_and_counted() {
        let mut r = Replay::new(2, &cfg(4, 1.0));
        r.insert(&rows(0..4)).unwrap();
        let mut out = SampleBatch::default();
        let mut g = rng();
        r.sample(4, 0.4, &mut g, &mut out).unwrap();
        let sampled = out.keys.clone();
        // Overwrite slots 0 and 1 (keys 0 and 1) before the update arrives.
        r.insert(&rows(4..6)).unwrap();
        r.update_priorities(&sampled, &[5.0, 5.0, 5.0, 5.0])
            .unwrap();
        let stale = sampled.iter().filter(|&&k| k < 2).count() as u64;
        assert_eq!(r.stale_updates(), stale);
        assert_eq!(
            (r.priority(0), r.priority(1)),
            (1.0, 1.0),
            "new rows keep their priority"
        );
        for &k in sampled.iter().filter(|&&k| k >= 2) {
            assert_eq!(r.priority(k as usize), 5.0);
        }
    }

    #[test]
    fn empty_zero_total_and_bad_beta_are_errors() {
        let mut r = Replay::new(2, &cfg(4, 0.6));
        let mut out = SampleBatch::default();
        let mut g = rng();
        assert_eq!(r.sample(4, 0.4, &mut g, &mut out), Err(ReplayError::Empty));
        r.insert(&rows(0..2)).unwrap();
        assert!(
            r.sample(4, f64::NAN, &mut g, &mut out)
                .unwrap_err()
                .to_string()
                .contains("β")
        );
        assert_eq!(
            r.sample(4, -0.1, &mut g, &mut out),
            Err(ReplayError::InvalidBeta(-0.1))
        );
        r.update_priorities(&[0, 1], &[0.0, 0.0]).unwrap();
        assert_eq!(
            r.sample(4, 0.4, &mut g, &mut out),
            Err(ReplayError::ZeroTotalPriority)
        );
        // One positive row: every draw is that row and its weight is 1.
        r.update_priorities(&[1], &[0.3]).unwrap();
        r.sample(4, 0.4, &mut g, &mut out).unwrap();
        assert_eq!(out.indices, [1, 1, 1, 1]);
        assert_eq!(out.weights, [1.0; 4]);
    }

    #[test]
    fn warm_sample_does_not_reallocate() {
        let mut r = filled(64, 0.6, |k| 1.0 + k as f64);
        let mut out = SampleBatch::with_capacity(32, 2);
        let mut g = rng();
        let ptrs = |o: &SampleBatch| (o.rows.as_ptr(), o.indices.as_ptr(), o.weights.as_ptr());
        let first = ptrs(&out);
        for batch in [32, 16, 32] {
            r.sample(batch, 0.4, &mut g, &mut out).unwrap();
            assert_eq!(out.len(), batch);
            assert_eq!(out.rows.len(), batch * 2);
            assert_eq!(ptrs(&out), first);
        }
    }

    #[test]
    fn beta_anneals_linearly_and_clamps() {
        let r = Replay::new(1, &cfg(4, 0.6));
        assert_eq!(r.beta_at(0.0), 0.4);
        assert!((r.beta_at(0.5) - 0.7).abs() < 1e-12);
        assert_eq!(r.beta_at(1.0), 1.0);
        assert_eq!(r.beta_at(-3.0), 0.4);
        assert_eq!(r.beta_at(7.0), 1.0);
        assert_eq!(r.beta_at(f64::NAN), 0.4);
    }

    #[test]
    fn replay_tree_rebuilds_periodically() {
        let mut r = filled(32, 0.6, |_| 1.0);
        let before = r.tree().rebuilds();
        let keys: Vec<Key> = (0..32).collect();
        let p = vec![2.0; 32];
        for _ in 0..(REBUILD_EVERY as usize).div_ceil(32) {
            r.update_priorities(&keys, &p).unwrap();
        }
        assert_eq!(r.tree().rebuilds(), before + 1);
        assert!((r.total_priority() - 32.0 * 2f64.powf(0.6)).abs() < 1e-9);
    }

    #[test]
    fn memory_at_default_capacity() {
        let r = Replay::new(284, &cfg(65536, 0.6));
        assert_eq!(r.memory_bytes(), 74_448_896 + 2 * 2 * 65536 * 8);
    }
}
