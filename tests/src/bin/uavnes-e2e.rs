//! The `uavnes` binary, built inside this package so the end-to-end tests get its path from
//! `CARGO_BIN_EXE_uavnes-e2e` (cargo sets it only for a package's own binaries; the other name
//! avoids an output-file collision with the learner's `uavnes`). Same entry point as
//! `learner/src/main.rs`; actors the learner spawns via `current_exe` are this binary too.

fn main() -> std::process::ExitCode {
    uavnes_learner::cli::main_entry()
}
