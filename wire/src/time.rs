//! CLOCK_MONOTONIC in nanoseconds, comparable between the processes of one host.
//!
//! `std::time::Instant` reads the same clock on Linux but hides its value, so it cannot travel
//! in a header. `shared` has no `libc` dependency; `clock_gettime` is declared here directly
//! (std links the C library anyway).

#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
mod imp {
    use core::ffi::{c_int, c_long};

    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: c_long,
    }

    const CLOCK_MONOTONIC: c_int = 1;

    unsafe extern "C" {
        fn clock_gettime(clockid: c_int, tp: *mut Timespec) -> c_int;
    }

    pub fn monotonic_ns() -> u64 {
        let mut ts = Timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec (64-bit Linux: time_t and long are i64).
        let rc = unsafe { clock_gettime(CLOCK_MONOTONIC, &mut ts) };
        if rc != 0 {
            return 0;
        }
        (ts.tv_sec as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(ts.tv_nsec as u64)
    }
}

#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
mod imp {
    use std::sync::OnceLock;
    use std::time::Instant;

    /// Fallback: nanoseconds since the first call in this process (NOT comparable across
    /// processes; latencies computed from it are meaningless between processes).
    pub fn monotonic_ns() -> u64 {
        static START: OnceLock<Instant> = OnceLock::new();
        START.get_or_init(Instant::now).elapsed().as_nanos() as u64
    }
}

/// CLOCK_MONOTONIC now, in nanoseconds (0 if the clock cannot be read).
pub fn monotonic_ns() -> u64 {
    imp::monotonic_ns()
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_advances() {
        let a = super::monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = super::monotonic_ns();
        assert!(a > 0 && b >= a + 1_000_000, "{a} {b}");
    }
}
