//! What both ends of the uavnes wire agree on: the configuration, the dimensions and the flat
//! layout of one transition, the random streams, and the MLP.

pub mod config;
pub mod dims;
pub mod streams;
pub mod transition;

pub use config::Config;
pub use dims::Dims;
pub use transition::RowLayout;
pub mod nn;
pub mod wire;
