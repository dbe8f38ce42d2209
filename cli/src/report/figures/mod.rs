//! The figures of a run, each written as `<stem>.png` and `<stem>.svg`: the training curve
//! (the paper's Fig. 3), the reward per step of each policy over an evaluation episode
//! (Fig. 4), the coverage ratio per evaluation episode (Fig. 5), the energy per policy, and a
//! top-down map of one evaluation episode per policy (cells, users, UAV trajectories).
//!
//! Every figure is first described as data (panels of series), then one renderer draws that
//! description on both backends, so the figures share the frame, the axes and the legend.
//! The font (DejaVu Sans) is compiled in: a fresh machine needs nothing but the binary.

use std::path::PathBuf;

mod data;
mod map;
mod render;
mod specs;

pub use data::read_evaluation;
pub use map::map;
pub use specs::{coverage_by_episode, energy, learning_curves, reward_by_step, training_curve};
pub use uavnes_learner::train::metrics::{MetricsError, MetricsRow, read_metrics};

/// Width and height of every figure: PNG pixels, SVG user units.
pub const FIGURE_SIZE: (u32, u32) = (1000, 600);

/// Why a figure could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Metrics(#[from] uavnes_learner::train::metrics::MetricsError),
    /// An `eval.json` that is not JSON or lacks the expected fields.
    #[error("{}: {message}", .path.display())]
    Evaluation { path: PathBuf, message: String },
    #[error("{figure}: nothing to plot")]
    NoData { figure: &'static str },
    #[error("the embedded font could not be loaded")]
    Font,
    #[error("drawing {}: {message}", .path.display())]
    Draw { path: PathBuf, message: String },
}
