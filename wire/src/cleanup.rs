//! Dead nodes and leftover files of a run.
//!
//! A node's liveness is a file lock held by its process: a SIGKILLed node is only found dead
//! when somebody looks ([`cleanup_dead`], node creation, service open). Removing its stale
//! resources also removes its ports from every service (so a blocked publisher sees the
//! subscriber disconnect) and emits `NOTIFIER_DEAD` on event services where it had notifiers.

use std::path::{Path, PathBuf};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{CleanupState, NodeState, NodeView};
use iceoryx2::prelude::{Node, ipc};

use super::RunId;
use super::error::WireError;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Removes the stale resources of every dead node of the node's run (the node's config
/// carries the run prefix, so other runs are untouched). Cheap enough to call every
/// heartbeat; returns how many dead nodes were cleaned.
pub fn cleanup_dead(node: &Node<ipc::Service>) -> CleanupState {
    node.try_cleanup_dead_nodes()
}

/// One node of a run, as the node monitor sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunNode {
    pub id: UniqueNodeId,
    /// `uavnes/<run>/<role>`, when its details are readable.
    pub name: Option<String>,
    pub pid: Option<i32>,
    /// "alive", "dead", "inaccessible" or "undefined".
    pub state: &'static str,
}

impl RunNode {
    /// Alive, or not provably dead (inaccessible).
    pub fn may_be_alive(&self) -> bool {
        matches!(self.state, "alive" | "inaccessible")
    }
}

/// The nodes of a run (for `inspect`, and to tell whether a run is still in use).
pub fn run_nodes(run: &RunId) -> Result<Vec<RunNode>, WireError> {
    let cfg = run.config()?;
    let mut out = Vec::new();
    Node::<ipc::Service>::list(&cfg, |s| {
        let (state, details) = match &s {
            NodeState::Alive(v) => ("alive", v.details().clone()),
            NodeState::Dead(v) => ("dead", v.details().clone()),
            NodeState::Inaccessible(_) => ("inaccessible", None),
            NodeState::Undefined(_) => ("undefined", None),
        };
        out.push(RunNode {
            id: *s.node_id(),
            name: details.as_ref().map(|d| d.name().to_string()),
            pid: details.as_ref().map(|d| d.process_id().value()),
            state,
        });
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|source| WireError::ListNodes {
        run: run.to_string(),
        source,
    })?;
    Ok(out)
}

/// What a cleanup did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct CleanupReport {
    pub dead_nodes_removed: usize,
    pub dead_nodes_failed: usize,
    pub files_removed: Vec<PathBuf>,
}

/// Removes the stale resources of the run's dead nodes without creating a node.
pub fn cleanup_dead_nodes_of_run(run: &RunId) -> Result<CleanupReport, WireError> {
    let cfg = run.config()?;
    let mut report = CleanupReport::default();
    Node::<ipc::Service>::list(&cfg, |s| {
        if let NodeState::Dead(view) = s {
            match view.try_remove_stale_resources() {
                Ok(()) => report.dead_nodes_removed += 1,
                Err(_) => report.dead_nodes_failed += 1,
            }
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|source| WireError::ListNodes {
        run: run.to_string(),
        source,
    })?;
    Ok(report)
}

fn scan(dir: &Path, prefix: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        let Ok(ft) = e.file_type() else { continue };
        if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path);
        } else if ft.is_dir() && depth > 0 {
            scan(&path, prefix, depth - 1, out);
        }
    }
}

/// Every file of the run: `/dev/shm/<prefix>*` and `<prefix>*` anywhere under the iceoryx2
/// root path (`/tmp/iceoryx2/` by default: `services/`, `nodes/`, `nodes/<node id>/`, the
/// `*.event` sockets). Empty after [`remove_run_files`].
pub fn run_files(run: &RunId) -> Result<Vec<PathBuf>, WireError> {
    let cfg = run.config()?;
    let prefix = run.file_prefix();
    let mut out = Vec::new();
    scan(Path::new(SHM_DIR), &prefix, 0, &mut out);
    let root = PathBuf::from(cfg.global.root_path().to_string());
    scan(&root, &prefix, 3, &mut out);
    out.sort();
    Ok(out)
}

/// Every run that has a file in `/dev/shm` or under the iceoryx2 root (live or not), from the
/// file names (`iox2_uavnes.<run>.`, in this process's domain): what `uavnes clean` looks at.
pub fn runs_with_files() -> Vec<RunId> {
    let prefix = crate::domain_prefix();
    let root = PathBuf::from(crate::domain_root(iceoryx2::config::Config::global_config()));
    let mut files = Vec::new();
    scan(Path::new(SHM_DIR), &prefix, 0, &mut files);
    scan(&root, &prefix, 3, &mut files);
    let mut runs: Vec<RunId> = files
        .iter()
        .filter_map(|p| {
            let name = p.file_name()?.to_string_lossy().into_owned();
            let rest = name.strip_prefix(prefix.as_str())?;
            RunId::new(rest.split('.').next()?).ok()
        })
        .collect();
    runs.sort();
    runs.dedup();
    runs
}

/// Removes everything a run left behind: stale resources of dead nodes (through iceoryx2),
/// then any remaining file with the run's prefix (static service configs of #1584, the
/// `*.global_mgmt` node counter iceoryx2 never removes, shm of a crashed creation) and
/// node directories left empty. Refuses with `RunInUse` while a node of the run may be alive.
/// Call it before reusing a run id and after a run ended.
pub fn remove_run_files(run: &RunId) -> Result<CleanupReport, WireError> {
    let alive = run_nodes(run)?.iter().filter(|n| n.may_be_alive()).count();
    if alive > 0 {
        return Err(WireError::RunInUse {
            run: run.to_string(),
            alive,
        });
    }
    let mut report = cleanup_dead_nodes_of_run(run)?;
    let cfg = run.config()?;
    let root = PathBuf::from(cfg.global.root_path().to_string());
    let keep = [
        root.clone(),
        PathBuf::from(cfg.global.service_dir().to_string()),
        PathBuf::from(cfg.global.node_dir().to_string()),
    ];
    let mut parents: Vec<PathBuf> = Vec::new();
    for path in run_files(run)? {
        let is_dir = std::fs::symlink_metadata(&path)
            .map(|m| m.is_dir())
            .unwrap_or(false);
        let r = if is_dir {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match r {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(source) => return Err(WireError::RemoveFile { path, source }),
        }
        if let Some(p) = path.parent()
            && p.starts_with(&root)
            && !keep.iter().any(|k| k == p)
            && !parents.iter().any(|q| q == p)
        {
            parents.push(p.to_path_buf());
        }
        report.files_removed.push(path);
    }
    // Node directories (`nodes/<node id>/`) whose files all belonged to the run.
    for p in parents {
        let _ = std::fs::remove_dir(&p); // fails (kept) unless empty
    }
    Ok(report)
}
