//! `metrics.csv`: one row per finished episode, its columns [`COLUMNS`], written and read here
//! only ([`MetricsWriter`], [`read_metrics`]).
//!
//! `critic_loss` and `actor_loss` are the mean losses (over agents, then over updates) of the
//! updates made since the previous row; a row after which no update was made (in lockstep,
//! the other episodes of a round) carries the previous row's, the losses of the latest
//! updates. `updates` counts every update so far, so a repeated loss is visible as an
//! unchanged count. Both losses are empty until the first update.

use crate::maddpg::UpdateStats;
use std::io::Write;
use std::path::{Path, PathBuf};
use uavnes_shared::episode::EpisodeStats;

/// The columns of `metrics.csv`, in order.
pub const COLUMNS: [&str; 10] = [
    "episode",
    "actor",
    "reward_per_step",
    "coverage",
    "uav_energy_j",
    "system_energy_j",
    "critic_loss",
    "actor_loss",
    "updates",
    "wall_s",
];

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsRow {
    pub episode: u64,
    pub actor: u32,
    pub reward_per_step: f64,
    /// NaN when the episode had no sleeping-cell users (written as `NaN`).
    pub coverage: f64,
    pub uav_energy_j: f64,
    pub system_energy_j: f64,
    /// NaN before the first update (written as an empty cell).
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub updates: u64,
    pub wall_s: f64,
}

/// Why `metrics.csv` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A line that does not parse; `line` counts from 1 (the header).
    #[error("{}:{line}: {message}", .path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// Running sums between two metrics rows, and the episodes waiting to be logged.
#[derive(Debug, Clone, Default)]
pub struct Totals {
    pub pending: Vec<(u32, EpisodeStats)>,
    critic_loss: f64,
    actor_loss: f64,
    n: u64,
    /// The losses of the latest updates (NaN before the first).
    last: (f64, f64),
    /// Exponential moving averages for the progress bar.
    pub coverage_ema: f64,
    pub reward_ema: f64,
}

impl Totals {
    pub fn new() -> Totals {
        Totals {
            last: (f64::NAN, f64::NAN),
            ..Totals::default()
        }
    }

    pub fn add_update(&mut self, s: &UpdateStats) {
        let mean = |v: &[f32]| v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64;
        self.critic_loss += mean(s.critic_loss());
        self.actor_loss += mean(s.actor_loss());
        self.n += 1;
    }

    /// The mean losses of the updates since the last call, or the latest ones when none ran.
    fn take_losses(&mut self) -> (f64, f64) {
        if self.n > 0 {
            let n = self.n as f64;
            self.last = (self.critic_loss / n, self.actor_loss / n);
            (self.critic_loss, self.actor_loss, self.n) = (0.0, 0.0, 0);
        }
        self.last
    }
}

pub struct MetricsWriter {
    file: std::io::BufWriter<std::fs::File>,
}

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

/// A loss as `metrics.csv` writes it: empty before the first update.
fn loss(v: f64) -> String {
    if v.is_nan() {
        String::new()
    } else {
        v.to_string()
    }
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
            writeln!(file, "{}", COLUMNS.join(","))?;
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
            "{episode},{actor},{},{},{},{},{},{},{updates},{wall_s:.3}",
            e.reward_per_step,
            e.coverage,
            e.uav_energy_j,
            e.system_energy_j,
            loss(cl),
            loss(al)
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

/// Reads `metrics.csv`, its columns looked up by name in its header (extra columns are
/// ignored). Blank lines are skipped; any other line that does not parse is an error naming
/// its line number. Empty loss cells read as NaN.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>, MetricsError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let parse_error = |line: usize, message: String| MetricsError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.trim().split(',').collect(),
        None => return Err(parse_error(1, "empty file, expected a header".into())),
    };
    let mut index = [0; COLUMNS.len()];
    for (slot, name) in index.iter_mut().zip(COLUMNS) {
        *slot = header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| parse_error(1, format!("header lacks the column `{name}`")))?;
    }
    let mut rows = Vec::new();
    for (n, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.trim().split(',').collect();
        if fields.len() != header.len() {
            return Err(parse_error(
                n,
                format!("expected {} fields, found {}", header.len(), fields.len()),
            ));
        }
        let field = |c: usize| fields[index[c]];
        let num = |c: usize| {
            field(c).parse::<f64>().map_err(|_| {
                parse_error(n, format!("{}: `{}` is not a number", COLUMNS[c], field(c)))
            })
        };
        let loss = |c: usize| {
            if field(c).is_empty() {
                Ok(f64::NAN)
            } else {
                num(c)
            }
        };
        let int = |c: usize| {
            field(c).parse::<u64>().map_err(|_| {
                parse_error(n, format!("{}: `{}` is not a count", COLUMNS[c], field(c)))
            })
        };
        rows.push(MetricsRow {
            episode: int(0)?,
            actor: u32::try_from(int(1)?)
                .map_err(|_| parse_error(n, format!("actor: `{}` is too large", field(1))))?,
            reward_per_step: num(2)?,
            coverage: num(3)?,
            uav_energy_j: num(4)?,
            system_energy_j: num(5)?,
            critic_loss: loss(6)?,
            actor_loss: loss(7)?,
            updates: int(8)?,
            wall_s: num(9)?,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(critic: f32, actor: f32) -> UpdateStats {
        let mut s = UpdateStats::default();
        s.push(critic, actor, 0.0);
        s.push(critic, actor, 0.0);
        s
    }

    /// Each row: the mean losses of the updates since the previous row, the previous row's
    /// when none ran since, empty before the first update; and it reads back as written.
    #[test]
    fn rows_carry_the_latest_losses_and_read_back() {
        let dir = std::env::temp_dir().join(format!("uavnes-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.csv");
        let _ = std::fs::remove_file(&path);
        let mut w = MetricsWriter::open(&path).unwrap();
        let mut t = Totals::new();
        let e = EpisodeStats {
            coverage: f64::NAN,
            ..EpisodeStats::default()
        };
        w.write(1, 0, &e, &mut t, 0, 0.0).unwrap();
        t.add_update(&stats(1.0, -2.0));
        t.add_update(&stats(3.0, -4.0));
        w.write(2, 1, &e, &mut t, 2, 0.5).unwrap();
        w.write(3, 0, &e, &mut t, 2, 0.6).unwrap();
        w.flush().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
        assert!(text.lines().nth(1).unwrap().contains(",,,0,"), "{text}");
        let rows = read_metrics(&path).unwrap();
        assert!(rows[0].critic_loss.is_nan() && rows[0].actor_loss.is_nan());
        assert_eq!((rows[1].critic_loss, rows[1].actor_loss), (2.0, -3.0));
        assert_eq!((rows[2].critic_loss, rows[2].actor_loss), (2.0, -3.0));
        assert!(rows[0].coverage.is_nan());
        assert_eq!(rows[2].updates, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
