//! Reverb-style rate limiter on samples per insert.
