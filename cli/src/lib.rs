//! The `uavnes` application: one module per command (`commands`), the evaluation report and
//! its figures (`report`), and the whole-system benchmarks (`bench_ipc`, `bench_soak`) and the learning protocol
//! (`bench_learning`).

pub mod bench_ipc;
pub mod bench_learning;
pub mod bench_soak;
pub mod commands;
pub mod report;
