//! `uavnes`: train, evaluate and inspect UAV controllers for energy-saving cellular networks.
//! Errors reach the user as one line and a non-zero exit.

fn main() -> std::process::ExitCode {
    uavnes::commands::main_entry()
}
