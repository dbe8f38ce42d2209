//! `metrics.csv`: one row per finished episode, with the mean losses of the updates since the
//! previous row.

use crate::maddpg::UpdateStats;
use std::io::Write;
use std::path::Path;
use uavnes_shared::episode::EpisodeStats;

/// Running sums between two metrics rows, and the episodes waiting to be logged.
#[derive(Debug, Clone, Default)]
pub struct Totals {
    pub pending: Vec<(u32, EpisodeStats)>,
    critic_loss: f64,
    actor_loss: f64,
    n: u64,
    /// Updates that stepped the actors.
    n_actor: u64,
    /// Exponential moving averages for the progress bar.
    pub coverage_ema: f64,
    pub reward_ema: f64,
}

impl Totals {
    pub fn add_update(&mut self, s: &UpdateStats) {
        let k = s.critic_loss.len().max(1) as f64;
        self.critic_loss += s.critic_loss.iter().map(|&x| f64::from(x)).sum::<f64>() / k;
        // With a policy delay d > 1 the actors step on every d-th update only.
        if !s.actor_loss.is_empty() {
            let k = s.actor_loss.len() as f64;
            self.actor_loss += s.actor_loss.iter().map(|&x| f64::from(x)).sum::<f64>() / k;
            self.n_actor += 1;
        }
        self.n += 1;
    }

    fn take_losses(&mut self) -> (f64, f64) {
        let mean = |sum: f64, n: u64| if n == 0 { f64::NAN } else { sum / n as f64 };
        let out = (
            mean(self.critic_loss, self.n),
            mean(self.actor_loss, self.n_actor),
        );
        self.critic_loss = 0.0;
        self.actor_loss = 0.0;
        self.n = 0;
        self.n_actor = 0;
        out
    }
}

pub struct MetricsWriter {
    file: std::io::BufWriter<std::fs::File>,
}

pub const HEADER: &str = "episode,actor,reward_per_step,coverage,uav_energy_j,system_energy_j,critic_loss,actor_loss,updates,wall_s";

/// On resume: drops the rows of episodes after the checkpoint's (a learner killed after its
/// last checkpoint logged them; the resumed run logs those episode numbers again). Returns how
/// many rows it dropped.
pub fn truncate_to(path: &Path, episodes: u64) -> std::io::Result<usize> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(0);
    };
    let mut kept = String::with_capacity(text.len());
    let mut dropped = 0;
    for (i, line) in text.lines().enumerate() {
        let ep = line.split(',').next().and_then(|f| f.parse::<u64>().ok());
        match ep {
            Some(e) if i > 0 && e > episodes => dropped += 1,
            _ if i > 0 && ep.is_none() => dropped += 1, // a torn last line
            _ => {
                kept.push_str(line);
                kept.push('\n');
            }
        }
    }
    if dropped > 0 {
        uavnes_shared::durable::write_atomic(path, kept.as_bytes())?;
    }
    Ok(dropped)
}

impl MetricsWriter {
    /// Appends to an existing file (resume) or starts one with the header.
    pub fn open(path: &Path) -> std::io::Result<MetricsWriter> {
        let exists = std::fs::metadata(path).is_ok_and(|m| m.len() > 0);
        let mut file = std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)?,
        );
        if !exists {
            writeln!(file, "{HEADER}")?;
        }
        Ok(MetricsWriter { file })
    }

    pub fn write(
        &mut self,
        episode: u64,
        actor: u32,
        e: &EpisodeStats,
        totals: &mut Totals,
        updates: u64,
        wall_s: f64,
    ) -> std::io::Result<()> {
        let (cl, al) = totals.take_losses();
        let a = 0.05;
        if !e.coverage.is_nan() {
            totals.coverage_ema = if episode == 1 {
                e.coverage
            } else {
                (1.0 - a) * totals.coverage_ema + a * e.coverage
            };
        }
        totals.reward_ema = if episode == 1 {
            e.reward_per_step
        } else {
            (1.0 - a) * totals.reward_ema + a * e.reward_per_step
        };
        writeln!(
            self.file,
            "{episode},{actor},{},{},{},{},{cl},{al},{updates},{wall_s:.3}",
            e.reward_per_step, e.coverage, e.uav_energy_j, e.system_energy_j
        )
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }

    /// Flushes and fsyncs: before a checkpoint, so the log on disk reaches the checkpoint's
    /// episode (a resume continues the log from there).
    pub fn sync(&mut self) -> std::io::Result<()> {
        self.file.flush()?;
        self.file.get_ref().sync_data()
    }
}
