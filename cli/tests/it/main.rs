//! The end-to-end tests of the `uavnes` binary and its report, one test binary: every module is
//! a file of this directory, and [`harness`] is what they share.

mod bad_input;
mod distributed;
mod equations;
mod evaluation;
mod faults;
mod figures;
mod harness;
mod multiprocess;
mod protocol;
mod reproducible;
