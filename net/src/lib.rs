//! One run across hosts: a [`gateway`] on each remote host serves that host's actors over
//! its own iceoryx2 exactly as the learner does, and relays them over Zenoh to the learner's
//! [`hub`], which stands in for them on the learner's iceoryx2. Neither the actors nor the
//! learner loop know that a network is in between; the zero-copy path on each host stays as
//! it is. The design and its guarantees: `docs/distributed.md`.
//!
//! - [`frame`]: what crosses the network, and its checks;
//! - [`link`]: Zenoh sessions, key expressions, endpoints;
//! - [`key`]: the run key a gateway must present;
//! - [`hub`]: the learner's end;
//! - [`gateway`]: a remote host's end.

pub mod frame;
pub mod gateway;
pub mod hub;
pub mod key;
pub mod link;

pub use hub::{HostView, Hub, HubOptions, HubView};
pub use link::Endpoint;
