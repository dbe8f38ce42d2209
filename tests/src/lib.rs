//! End-to-end tests live in tests/tests/; the harness they share is [`harness`].

pub mod harness;
