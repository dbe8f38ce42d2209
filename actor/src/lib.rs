//! One uavnes actor: the decentralised actor networks (forward only), OU exploration noise and
//! the rollout of its vectorised environments into transition rows.

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod noise;
pub mod policy;
pub mod rollout;

pub use noise::OuNoise;
pub use policy::{ActorNets, Decentralised};
pub use rollout::Rollout;
