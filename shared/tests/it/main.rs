//! The configuration's tests, one test binary: loading, merging, validation, fingerprints and
//! bad input.

mod config;
mod config_bad_input;
