//! Reverb-style `SampleToInsertRatio` rate limiter: keeps the learner's sampled rows per
//! inserted row near `samples_per_insert`, so that training neither overfits a slowly filling
//! replay (learner ahead) nor wastes the actors' experience (actors ahead).
//!
//! # Semantics
//!
//! Everything is counted in rows: an insert of a 64-row message counts 64 inserts, a sample of a
//! batch of B counts B samples. With `spi = samples_per_insert`,
//!
//! ```text
//! diff     = inserts·spi − samples
//! min_diff = min_size_to_sample·spi − error_buffer
//! max_diff = min_size_to_sample·spi + error_buffer
//! size     = min(inserts, capacity)        (the replay is FIFO and never deletes)
//!
//! insert of n allowed ⇔ size + n ≤ min_size_to_sample  ∨  diff + n·spi ≤ max_diff
//! sample of n allowed ⇔ size ≥ min_size_to_sample      ∧  diff − n     ≥ min_diff
//! ```
//!
//! An insert of n is allowed exactly when n single-row inserts in a row would each be allowed
//! by Reverb's one-row rule (`size < min_size ∨ diff + spi ≤ max_diff`), and likewise for
//! samples; this is also Reverb's current multi-item rule. The first `min_size_to_sample` rows are
//! free; after that `samples − (inserts − min_size_to_sample)·spi` stays within ±`error_buffer`,
//! i.e. the observed ratio converges to `spi` with an error that shrinks as 1/inserts.
//!
//! # Blocking
//!
//! The learner is single-threaded and the limiter never sleeps or waits: "blocked" means the
//! caller declines to do the operation now. A blocked insert is backpressure (stop draining the
//! actors' channel, or with [`OnFull::Drop`] drop the rows and [`RateLimiter::record_dropped`]
//! them); a blocked sample means "do not train now, go and take inserts". The caller measures
//! how long it stalled and reports it with `record_*_blocked`, so the counters show which side
//! is the bottleneck.
//!
//! # No deadlock
//!
//! Once `size ≥ min_size_to_sample`, the caller can always make progress iff at every `diff`
//! either one row can be inserted or one batch of B rows can be sampled. The single-row insert is
//! blocked iff `diff > max_diff − spi`, the sample iff `diff < min_diff + B`; some `diff` is in
//! both iff `max_diff − spi < min_diff + B`, i.e. iff `2·error_buffer < spi + B`. So
//! construction requires **`2·error_buffer ≥ samples_per_insert + batch_size`**. (Before
//! `min_size_to_sample` a single-row insert is always allowed, so the gate cannot deadlock.) This
//! is exact when `diff` can take any real value; when `spi` is an integer the diffs are integers
//! and `2·error_buffer ≥ spi + B − 1` would already do, a sliver of half a row that is refused
//! rather than reasoned about. The defaults (spi 32, B 256, error_buffer 4096) pass with a wide
//! margin.
//!
//! The condition assumes inserts can go in one row at a time: a caller that only ever inserts
//! whole messages of m rows needs `2·error_buffer ≥ m·spi + B` and `error_buffer ≥ (m − 1)·spi`
//! instead. Use [`RateLimiter::insertable`] to take the part of a message that fits (and keep or
//! drop the rest), which is deadlock-free under the checked condition.
//!
//! Comparisons allow a rounding slack of a few ulps of the counters' magnitude (far below one
//! row), so that a configuration exactly on the boundary cannot deadlock through floating-point
//! rounding of `inserts·spi`.

use std::time::Duration;
use uavnes_shared::config::{self, OnFull};

/// A configuration the limiter refuses because it could never sample, or could deadlock.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RateLimiterError {
    #[error("rate_limiter.min_size_to_sample must be at least 1")]
    ZeroMinSize,
    #[error("the replay capacity must be at least 1")]
    ZeroCapacity,
    #[error("the sample batch size must be at least 1")]
    ZeroBatch,
    #[error(
        "rate_limiter.min_size_to_sample = {min_size} exceeds the replay capacity {capacity}, \
         so sampling could never start"
    )]
    MinSizeExceedsCapacity { min_size: u64, capacity: u64 },
    #[error("rate_limiter.samples_per_insert = {0} must be finite and positive")]
    InvalidSamplesPerInsert(f64),
    #[error("rate_limiter.error_buffer = {0} must be finite and non-negative")]
    InvalidErrorBuffer(f64),
    #[error(
        "rate_limiter.error_buffer = {error_buffer} can deadlock with samples_per_insert = {spi} \
         and batch size {batch_size}: it must be at least (samples_per_insert + batch_size) / 2 \
         = {needed}"
    )]
    ErrorBufferTooSmall {
        error_buffer: f64,
        spi: f64,
        batch_size: u64,
        needed: f64,
    },
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    spi: f64,
    min_size: u64,
    error_buffer: f64,
    min_diff: f64,
    max_diff: f64,
    capacity: u64,
    batch_size: u64,
    on_full: OnFull,
    inserts: u64,
    samples: u64,
    dropped: u64,
    insert_blocked: Duration,
    sample_blocked: Duration,
}

impl RateLimiter {
    /// `batch_size` is the rows per sample (the learner's minibatch), `capacity` the replay's.
    pub fn new(
        cfg: &config::RateLimiter,
        batch_size: usize,
        capacity: usize,
    ) -> Result<RateLimiter, RateLimiterError> {
        let limiter = Self::unchecked(cfg, batch_size, capacity);
        limiter.validate()?;
        Ok(limiter)
    }

    fn unchecked(cfg: &config::RateLimiter, batch_size: usize, capacity: usize) -> RateLimiter {
        let spi = cfg.samples_per_insert;
        let min_size = u64::from(cfg.min_size_to_sample);
        let error_buffer = cfg.error_buffer;
        RateLimiter {
            spi,
            min_size,
            error_buffer,
            min_diff: min_size as f64 * spi - error_buffer,
            max_diff: min_size as f64 * spi + error_buffer,
            capacity: capacity as u64,
            batch_size: batch_size as u64,
            on_full: cfg.on_full,
            inserts: 0,
            samples: 0,
            dropped: 0,
            insert_blocked: Duration::ZERO,
            sample_blocked: Duration::ZERO,
        }
    }

    fn validate(&self) -> Result<(), RateLimiterError> {
        use RateLimiterError as E;
        if self.min_size == 0 {
            return Err(E::ZeroMinSize);
        }
        if self.capacity == 0 {
            return Err(E::ZeroCapacity);
        }
        if self.batch_size == 0 {
            return Err(E::ZeroBatch);
        }
        if self.min_size > self.capacity {
            return Err(E::MinSizeExceedsCapacity {
                min_size: self.min_size,
                capacity: self.capacity,
            });
        }
        if !(self.spi.is_finite() && self.spi > 0.0) {
            return Err(E::InvalidSamplesPerInsert(self.spi));
        }
        if !(self.error_buffer.is_finite() && self.error_buffer >= 0.0) {
            return Err(E::InvalidErrorBuffer(self.error_buffer));
        }
        let needed = (self.spi + self.batch_size as f64) / 2.0;
        if self.error_buffer < needed {
            return Err(E::ErrorBufferTooSmall {
                error_buffer: self.error_buffer,
                spi: self.spi,
                batch_size: self.batch_size,
                needed,
            });
        }
        Ok(())
    }

    /// Rows in the table: the replay is FIFO and never deletes, so it only grows to capacity.
    pub fn size(&self) -> u64 {
        self.inserts.min(self.capacity)
    }

    /// `inserts·spi − samples`, in sampled rows.
    pub fn diff(&self) -> f64 {
        self.inserts as f64 * self.spi - self.samples as f64
    }

    /// Rounding guard for the bound comparisons, see the module docs.
    fn slack(&self, n: f64) -> f64 {
        let magnitude =
            self.inserts as f64 * self.spi + self.samples as f64 + self.max_diff.abs() + n;
        8.0 * f64::EPSILON * magnitude
    }

    pub fn can_insert(&self, n: usize) -> bool {
        if n == 0 || self.size().saturating_add(n as u64) <= self.min_size {
            return true;
        }
        let add = n as f64 * self.spi;
        self.diff() + add <= self.max_diff + self.slack(add)
    }

    pub fn can_sample(&self, n: usize) -> bool {
        if n == 0 {
            return true;
        }
        if self.size() < self.min_size {
            return false;
        }
        self.diff() - n as f64 >= self.min_diff - self.slack(n as f64)
    }

    /// How many of `n` rows may be inserted now: the largest `k ≤ n` with `can_insert(k)`.
    pub fn insertable(&self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        let gate = self.min_size.saturating_sub(self.size());
        let room = ((self.max_diff - self.diff()) / self.spi).floor();
        let by_diff = if room > 0.0 { room as u64 } else { 0 };
        let mut k = usize::try_from(gate.max(by_diff))
            .unwrap_or(usize::MAX)
            .min(n);
        // The closed form can be off by one against the slack-aware predicate.
        while k > 0 && !self.can_insert(k) {
            k -= 1;
        }
        while k < n && self.can_insert(k + 1) {
            k += 1;
        }
        k
    }

    /// Counts `n` inserted rows. Does not check: the caller asked `can_insert` / `insertable`
    /// (or knowingly overrides the limit).
    pub fn insert(&mut self, n: usize) {
        self.inserts += n as u64;
    }

    /// Counts `n` sampled rows. Does not check, like [`RateLimiter::insert`].
    pub fn sample(&mut self, n: usize) {
        self.samples += n as u64;
    }

    /// `can_insert(n)` and, if so, `insert(n)`.
    pub fn try_insert(&mut self, n: usize) -> bool {
        let ok = self.can_insert(n);
        if ok {
            self.insert(n);
        }
        ok
    }

    /// `can_sample(n)` and, if so, `sample(n)`.
    pub fn try_sample(&mut self, n: usize) -> bool {
        let ok = self.can_sample(n);
        if ok {
            self.sample(n);
        }
        ok
    }

    /// Rows refused under [`OnFull::Drop`]; they are not inserts.
    pub fn record_dropped(&mut self, n: usize) {
        self.dropped += n as u64;
    }

    pub fn record_insert_blocked(&mut self, d: Duration) {
        self.insert_blocked += d;
    }

    pub fn record_sample_blocked(&mut self, d: Duration) {
        self.sample_blocked += d;
    }

    /// samples / inserts so far; 0 before the first insert (nothing can have been sampled).
    pub fn samples_per_insert_observed(&self) -> f64 {
        if self.inserts == 0 {
            0.0
        } else {
            self.samples as f64 / self.inserts as f64
        }
    }

    pub fn inserts(&self) -> u64 {
        self.inserts
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    pub fn insert_blocked(&self) -> Duration {
        self.insert_blocked
    }

    pub fn sample_blocked(&self) -> Duration {
        self.sample_blocked
    }

    pub fn samples_per_insert(&self) -> f64 {
        self.spi
    }

    pub fn min_size_to_sample(&self) -> u64 {
        self.min_size
    }

    pub fn error_buffer(&self) -> f64 {
        self.error_buffer
    }

    pub fn min_diff(&self) -> f64 {
        self.min_diff
    }

    pub fn max_diff(&self) -> f64 {
        self.max_diff
    }

    pub fn batch_size(&self) -> u64 {
        self.batch_size
    }

    pub fn capacity(&self) -> u64 {
        self.capacity
    }

    pub fn on_full(&self) -> OnFull {
        self.on_full
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn cfg(min: u32, spi: f64, eb: f64) -> config::RateLimiter {
        config::RateLimiter {
            min_size_to_sample: min,
            samples_per_insert: spi,
            error_buffer: eb,
            on_full: OnFull::Block,
        }
    }

    /// Inserts single rows while allowed; returns how many went in.
    fn fill(l: &mut RateLimiter) -> usize {
        let mut k = 0;
        while l.try_insert(1) {
            k += 1;
            assert!(k < 1_000_000, "inserts never block");
        }
        k
    }

    #[test]
    fn blocks_exactly_at_both_bounds() {
        // min 10, spi 2, eb 5: min_diff 15, max_diff 25; 2·5 ≥ 2 + 4.
        let mut l = RateLimiter::new(&cfg(10, 2.0, 5.0), 4, 100).unwrap();
        assert_eq!((l.min_diff(), l.max_diff()), (15.0, 25.0));
        // Gate: size + n ≤ 10, or diff: 2n ≤ 25.
        assert!(l.can_insert(12) && !l.can_insert(13));
        assert_eq!(l.insertable(100), 12);
        for k in 0..12 {
            assert!(l.can_insert(1), "insert {k}");
            // Sampling opens at size 10, not before.
            assert_eq!(l.can_sample(1), k >= 10, "sample after {k} inserts");
            l.insert(1);
        }
        // diff = 24: one more row would make 26 > 25.
        assert_eq!(l.diff(), 24.0);
        assert!(!l.can_insert(1));
        assert_eq!(l.insertable(5), 0);
        // Samples allowed while diff − n ≥ 15: up to 9 rows.
        assert!(l.can_sample(9) && !l.can_sample(10));
        l.sample(4); // diff 20
        assert!(l.can_insert(2) && !l.can_insert(3));
        assert_eq!(l.insertable(10), 2);
        l.sample(4); // diff 16
        assert!(l.can_sample(1) && !l.can_sample(2));
        assert!(!l.can_sample(4), "a full batch waits for inserts");
        assert!(l.can_insert(4) && !l.can_insert(5));
        // Landing exactly on a bound is allowed: eb 6 gives max_diff 26, min_diff 14.
        let mut l = RateLimiter::new(&cfg(10, 2.0, 6.0), 4, 100).unwrap();
        assert_eq!(fill(&mut l), 13, "diff 26 = max_diff is reachable");
        assert_eq!(l.diff(), l.max_diff());
        assert!(
            l.can_sample(12) && !l.can_sample(13),
            "26 − 12 = 14 = min_diff"
        );
        // Zero-row operations are always allowed and change nothing.
        assert!(l.can_insert(0) && l.can_sample(0));
        assert_eq!(l.insertable(0), 0);
    }

    #[test]
    fn min_size_gates_sampling_whatever_the_diff() {
        // A huge error buffer makes the diff irrelevant: only the gate decides.
        let mut l = RateLimiter::new(&cfg(50, 1.0, 1e9), 8, 50).unwrap();
        for _ in 0..49 {
            l.insert(1);
            assert!(!l.can_sample(1));
        }
        l.insert(1);
        assert_eq!(l.size(), 50);
        assert!(l.can_sample(8));
        // Size is capped by capacity: inserts past it keep size at 50.
        l.insert(1000);
        assert_eq!((l.size(), l.inserts()), (50, 1050));
    }

    #[test]
    fn impossible_settings_are_rejected() {
        use RateLimiterError as E;
        let ok = cfg(100, 4.0, 10.0);
        assert!(
            RateLimiter::new(&ok, 16, 1000).is_ok(),
            "2·10 ≥ 4 + 16, exactly on the bound"
        );
        assert_eq!(
            RateLimiter::new(&cfg(100, 4.0, 9.99), 16, 1000).unwrap_err(),
            E::ErrorBufferTooSmall {
                error_buffer: 9.99,
                spi: 4.0,
                batch_size: 16,
                needed: 10.0
            }
        );
        assert!(matches!(
            RateLimiter::new(&cfg(100, 4.0, 0.0), 1, 1000),
            Err(E::ErrorBufferTooSmall { .. })
        ));
        assert_eq!(
            RateLimiter::new(&cfg(0, 4.0, 10.0), 16, 1000).unwrap_err(),
            E::ZeroMinSize
        );
        assert_eq!(
            RateLimiter::new(&cfg(1001, 4.0, 10.0), 16, 1000).unwrap_err(),
            E::MinSizeExceedsCapacity {
                min_size: 1001,
                capacity: 1000
            }
        );
        assert_eq!(RateLimiter::new(&ok, 16, 0).unwrap_err(), E::ZeroCapacity);
        assert_eq!(RateLimiter::new(&ok, 0, 1000).unwrap_err(), E::ZeroBatch);
        for spi in [f64::NAN, f64::INFINITY, 0.0, -1.0] {
            assert!(matches!(
                RateLimiter::new(&cfg(100, spi, 10.0), 16, 1000),
                Err(E::InvalidSamplesPerInsert(_))
            ));
        }
        for eb in [f64::NAN, f64::INFINITY, -1.0] {
            assert!(matches!(
                RateLimiter::new(&cfg(100, 4.0, eb), 16, 1000),
                Err(E::InvalidErrorBuffer(_))
            ));
        }
        // The shipped defaults pass.
        let d = uavnes_shared::config::Config::default_scenario();
        RateLimiter::new(
            &d.rate_limiter,
            d.maddpg.batch_size as usize,
            d.replay.capacity as usize,
        )
        .unwrap();
    }

    #[test]
    fn a_rejected_setting_really_deadlocks() {
        // spi 1, B 8, eb 2: 2·2 < 1 + 8. Greedy inserts reach diff 12 = max_diff, where
        // neither a row (13 > 12) nor a batch (12 − 8 < min_diff 8) is allowed.
        let c = cfg(10, 1.0, 2.0);
        assert!(RateLimiter::new(&c, 8, 100).is_err());
        let mut l = RateLimiter::unchecked(&c, 8, 100);
        assert_eq!(fill(&mut l), 12);
        assert!(!l.can_insert(1) && !l.can_sample(8), "stuck");
    }

    #[test]
    fn boundary_settings_never_deadlock() {
        // 2·eb = spi + B exactly, with fractional spi, walked adversarially: always take the
        // operation that pushes diff towards the deadlock band, and check one is always open.
        for (spi, batch) in [(1.0, 8usize), (0.75, 5), (3.5, 7), (32.0, 256), (0.1, 3)] {
            let eb = (spi + batch as f64) / 2.0;
            let mut l = RateLimiter::new(&cfg(20, spi, eb), batch, 1000).unwrap();
            fill(&mut l);
            for step in 0..20_000 {
                let (ci, cs) = (l.can_insert(1), l.can_sample(batch));
                assert!(
                    ci || cs,
                    "deadlock: spi {spi} B {batch} step {step} diff {}",
                    l.diff()
                );
                // Prefer inserting when sampling is closed, sampling when inserting is closed,
                // and alternate otherwise.
                if cs && (!ci || step % 2 == 0) {
                    l.sample(batch);
                } else {
                    l.insert(1);
                }
            }
        }
    }

    #[test]
    fn random_interleaving_keeps_the_ratio_within_the_error_buffer() {
        let (min, spi, eb, batch) = (64u32, 4.0, 40.0, 16usize);
        let mut c = cfg(min, spi, eb);
        c.on_full = OnFull::Drop;
        let mut l = RateLimiter::new(&c, batch, 256).unwrap();
        let mut g = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut offered = 0u64;
        for step in 0..200_000 {
            assert!(
                l.can_insert(1) || l.can_sample(batch),
                "deadlock at step {step}"
            );
            if g.random_bool(0.5) {
                // An actor message of 1..=8 rows: take what fits, drop the rest.
                let n = g.random_range(1..=8);
                offered += n as u64;
                let k = l.insertable(n);
                assert!(l.can_insert(k) && (k == n || !l.can_insert(k + 1)));
                l.insert(k);
                if k < n {
                    l.record_dropped(n - k);
                    l.record_insert_blocked(Duration::from_micros(1));
                }
            } else if !l.try_sample(batch) {
                l.record_sample_blocked(Duration::from_micros(1));
            }
            // The bounds hold at every step, not just on average.
            assert!(
                l.diff() <= l.max_diff(),
                "step {step}: diff {} above",
                l.diff()
            );
            if l.samples() > 0 {
                assert!(
                    l.diff() >= l.min_diff(),
                    "step {step}: diff {} below",
                    l.diff()
                );
                let lag = l.samples() as f64 - (l.inserts() - u64::from(min)) as f64 * spi;
                assert!(
                    lag.abs() <= eb,
                    "step {step}: samples off target by {lag} rows"
                );
            }
        }
        assert_eq!(l.inserts() + l.dropped(), offered);
        assert!(l.dropped() > 0 && l.samples() > 0);
        assert!(l.insert_blocked() > Duration::ZERO && l.sample_blocked() > Duration::ZERO);
        let observed = l.samples_per_insert_observed();
        let bound = (f64::from(min) * spi + eb) / l.inserts() as f64;
        assert!(
            (observed - spi).abs() <= bound,
            "observed spi {observed}, target {spi} ± {bound}"
        );
        assert!((observed - spi).abs() < 0.01 * spi);
    }
}
