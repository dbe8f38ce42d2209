//! A run as a set of processes and files: its id, whether its processes live, whether its
//! shared memory fits, and removing its files when its last process leaves.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::{NodeRole, RunId, WireError, WireParams, qos};

/// Why a run cannot start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(
        "not enough shared memory: {dir} has {free_mib:.0} MiB free, the run needs about {need_mib:.0} MiB \
         for {actors} actor(s) ({per_actor_mib:.1} MiB each); enlarge it (docker: --shm-size) or lower \
         ipc.batch_rows / ipc.subscriber_buffer / --actors"
    )]
    ShmTooSmall {
        dir: String,
        free_mib: f64,
        need_mib: f64,
        per_actor_mib: f64,
        actors: usize,
    },
    #[error("cannot read the free space of {dir}")]
    Statvfs {
        dir: String,
        #[source]
        source: std::io::Error,
    },
}

/// A fresh run id: `r<pid>-<seconds since 2020 in base 36><microseconds>`, at most 32 chars.
pub fn new_run_id() -> RunId {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let secs = now.as_secs().saturating_sub(1_577_836_800); // 2020-01-01
    let id = format!(
        "r{}-{}{:06}",
        std::process::id(),
        base36(secs),
        now.subsec_micros()
    );
    RunId::new(&id).expect("a generated run id is valid")
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).expect("ascii")
}

/// Shared memory the run's services map with `actors` actors, by the wire layer's estimates
/// (transitions dominate; control and stats are a few KiB).
pub fn shm_estimate(params: &WireParams, n_params: usize, actors: usize) -> u64 {
    (qos::transitions_shm_bytes(params) * actors + qos::weights_shm_bytes(params, n_params)) as u64
        + (1 << 20)
}

/// Free bytes of the file system at `dir` (for non-root users: `f_bavail`).
pub fn free_bytes(dir: &Path) -> Result<u64, RunError> {
    use std::os::unix::ffi::OsStrExt;
    let err = |source| RunError::Statvfs {
        dir: dir.display().to_string(),
        source,
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| err(std::io::Error::from(std::io::ErrorKind::InvalidInput)))?;
    // SAFETY: `c` is a valid C string, `st` a properly sized, writable statvfs.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    if rc != 0 {
        return Err(err(std::io::Error::last_os_error()));
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Refuses to start when `/dev/shm` cannot hold the run: iceoryx2 would fail (or the kernel
/// SIGBUS the process) in the middle of the run instead.
pub fn check_shm_space(
    params: &WireParams,
    n_params: usize,
    actors: usize,
) -> Result<(), RunError> {
    let dir = Path::new(crate::SHM_DIR);
    let free = free_bytes(dir)?;
    let need = shm_estimate(params, n_params, actors);
    if free < need {
        let mib = |b: u64| b as f64 / (1 << 20) as f64;
        return Err(RunError::ShmTooSmall {
            dir: dir.display().to_string(),
            free_mib: mib(free),
            need_mib: mib(need),
            per_actor_mib: mib(qos::transitions_shm_bytes(params) as u64),
            actors,
        });
    }
    Ok(())
}

/// Whether a process of the run may still be alive.
pub fn run_is_live(run: &RunId) -> bool {
    crate::run_nodes(run)
        .map(|n| n.iter().any(|n| n.may_be_alive()))
        .unwrap_or(true)
}

/// Whether the run has a live learner node.
pub fn learner_alive(run: &RunId) -> Result<bool, WireError> {
    let name = NodeRole::Learner.node_name(run);
    Ok(crate::run_nodes(run)?
        .iter()
        .any(|n| n.state == "alive" && n.name.as_deref() == Some(name.as_str())))
}

/// The last process of a run removes the files iceoryx2 leaves (the node counter segment,
/// leftovers of dead nodes). Call after dropping this process's node. While other nodes are
/// alive it waits up to `wait` for them (they may be leaving at this moment), then leaves the
/// job to them. Returns whether the run's files are gone.
pub fn remove_run_files_if_last(run: &RunId, wait: Duration) -> bool {
    let start = Instant::now();
    loop {
        match crate::remove_run_files(run) {
            Ok(_) => return crate::run_files(run).map(|f| f.is_empty()).unwrap_or(false),
            Err(WireError::RunInUse { .. }) if start.elapsed() < wait => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(_) => return false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_valid_and_short() {
        let a = new_run_id();
        assert!(a.as_str().len() <= crate::MAX_RUN_ID_LEN, "{a}");
        assert!(a.as_str().starts_with('r'));
        assert_eq!(base36(0), "0");
        assert_eq!(base36(36 * 36 - 1), "zz");
        // Worst case: 10-digit pid, 8 base-36 digits, 6 of microseconds.
        let worst = format!(
            "r{}-{}{:06}",
            u32::MAX,
            base36(u64::from(u32::MAX) * 36),
            999_999
        );
        assert!(worst.len() <= crate::MAX_RUN_ID_LEN, "{worst}");
    }

    #[test]
    fn shm_free_space_is_readable() {
        assert!(free_bytes(Path::new("/dev/shm")).is_ok());
    }
}
