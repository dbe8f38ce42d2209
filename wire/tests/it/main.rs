//! The wire's tests, one test binary: real iceoryx2 services between threads, and the
//! validation of every header field.

mod ipc;
mod validation;
