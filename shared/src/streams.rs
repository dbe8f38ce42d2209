//! Every random stream of a run derives from the run seed, the actor id and a stream name, so
//! the same seed and actor count reproduce a run, and no two streams overlap by accident.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator every stream uses: fast, small state, portable and reproducible.
pub type StreamRng = Xoshiro256PlusPlus;

/// What a stream is for; part of its seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Users, traffic, cell events and UAV start positions of an episode.
    Episode,
    /// Small-scale fading, a fixed number of draws per step (common random numbers).
    Fading,
    /// A policy's own randomness (Random, k-means++ restarts).
    Policy,
    /// Exploration noise of an actor.
    Exploration,
    /// Network initialisation.
    Init,
    /// Replay sampling.
    Replay,
}

/// SplitMix64 finaliser: a bijective mix, so distinct inputs give distinct seeds.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of one stream: (run seed, stream, index) → u64. `index` is the episode number for
/// per-episode streams, the actor id for per-actor ones.
pub fn seed_of(run_seed: u64, stream: Stream, index: u64) -> u64 {
    mix64(mix64(mix64(run_seed) ^ (stream as u64 + 1)) ^ index)
}

pub fn rng(run_seed: u64, stream: Stream, index: u64) -> StreamRng {
    StreamRng::seed_from_u64(seed_of(run_seed, stream, index))
}

/// The run seed an actor process hands its `Rollout`: the run seed itself for the first
/// process of an id (so a run reproduces), a seed derived from (run seed, actor id, generation)
/// for a later process of the same id (a respawn, a scale-up reusing the id), so it does not
/// replay the episodes and noise of the process it replaces.
pub fn actor_generation_seed(run_seed: u64, actor_id: u32, generation: u32) -> u64 {
    if generation == 0 {
        return run_seed;
    }
    mix64(seed_of(
        run_seed,
        Stream::Exploration,
        (u64::from(generation) << 32) | u64::from(actor_id),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_and_repeat() {
        let a: u64 = rng(1, Stream::Episode, 0).random();
        let b: u64 = rng(1, Stream::Episode, 0).random();
        let c: u64 = rng(1, Stream::Fading, 0).random();
        let d: u64 = rng(1, Stream::Episode, 1).random();
        let e: u64 = rng(2, Stream::Episode, 0).random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e && c != d);
    }

    #[test]
    fn a_later_generation_of_an_actor_gets_another_seed() {
        assert_eq!(actor_generation_seed(7, 1, 0), 7);
        let g1 = actor_generation_seed(7, 1, 1);
        assert_ne!(g1, 7);
        assert_ne!(g1, actor_generation_seed(7, 1, 2));
        assert_ne!(g1, actor_generation_seed(7, 2, 1));
        assert_ne!(g1, actor_generation_seed(8, 1, 1));
    }
}
