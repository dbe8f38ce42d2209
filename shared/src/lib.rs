//! The plain types every part of uavnes agrees on: the configuration, the dimensions and the
//! flat layout of one transition, the random streams, durable file writes, the MLP, and a small
//! pool of persistent threads.

pub mod config;
pub mod dims;
pub mod durable;
pub mod episode;
pub mod pool;
pub mod streams;
pub mod transition;

pub use config::Config;
pub use dims::Dims;
pub use transition::RowLayout;
pub mod nn;
