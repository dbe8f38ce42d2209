//! The actor side of uavnes: the decentralised actor networks (forward only), OU exploration
//! noise, the rollout of its vectorised environments into transition rows (with the n-step
//! adder), the one actor loop ([`worker`]) and the actor process over iceoryx2 ([`process`]).

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod noise;
pub mod policy;
pub mod process;
pub mod rollout;
pub mod worker;

pub use noise::OuNoise;
pub use policy::{ActorNets, Decentralised, actor_shape};
pub use rollout::Rollout;
