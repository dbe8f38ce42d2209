//! The figures: every function writes a PNG of the figure size and a well-formed SVG, the
//! same inputs give the same SVG bytes, and a malformed metrics line names its line number.

use std::path::{Path, PathBuf};
use uavnes::report::figures::{self, FIGURE_SIZE, FigureError};
use uavnes_envsim::evaluation::{EpisodeStats, PolicyEvaluation, QosContinuity};

/// A fresh directory under the system's temp dir, unique to this process and `name`.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("uavnes-figures-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A metrics.csv of `n` episodes with a rising reward, some NaN coverage and NaN losses.
fn write_metrics(dir: &Path, n: u64) -> PathBuf {
    let mut csv = String::from(
        "episode,actor,reward_per_step,coverage,uav_energy_j,system_energy_j,critic_loss,actor_loss,updates,wall_s\n",
    );
    for e in 1..=n {
        let t = e as f64 / n as f64;
        let wiggle = ((e * 7919) % 13) as f64 / 13.0 - 0.5;
        let reward = -1.0 + 0.8 * t + 0.2 * wiggle;
        let coverage = if e % 9 == 0 {
            "NaN".to_string()
        } else {
            format!("{}", (0.4 + 0.5 * t + 0.1 * wiggle).clamp(0.0, 1.0))
        };
        let loss = if e < 5 {
            "NaN".to_string()
        } else {
            format!("{}", 1.0 / e as f64)
        };
        csv.push_str(&format!(
            "{e},{},{reward},{coverage},{},{},{loss},{loss},{},{:.3}\n",
            e % 2,
            1000.0 + e as f64,
            50_000.0 + e as f64,
            e * 10,
            e as f64 * 0.5
        ));
    }
    let path = dir.join("metrics.csv");
    std::fs::write(&path, csv).unwrap();
    path
}

fn results() -> Vec<PolicyEvaluation> {
    let policies = [
        ("maddpg", 0.9, 0.2),
        ("greedy", 0.7, 0.0),
        ("knn", 0.6, -0.1),
        ("random", 0.3, -0.5),
        ("all-on", f64::NAN, 0.1),
    ];
    policies
        .iter()
        .enumerate()
        .map(|(k, &(name, coverage, reward))| PolicyEvaluation {
            policy: name.to_string(),
            episodes: (0..8)
                .map(|e| EpisodeStats {
                    coverage: if e == 3 {
                        f64::NAN
                    } else {
                        coverage - 0.02 * e as f64
                    },
                    reward_per_step: reward + 0.01 * e as f64,
                    uav_energy_j: 4.0e5 + 3.0e4 * k as f64 + 1.0e3 * e as f64,
                    system_energy_j: 2.0e6 - 1.0e5 * k as f64 + 2.0e4 * e as f64,
                    all_on_energy_j: 2.5e6,
                    steps_with_sleeping_users: if e == 3 { 0 } else { 50 },
                })
                .collect(),
            qos: (0..8)
                .map(|e| QosContinuity {
                    held_steps: 40 + e,
                    checked_steps: 50,
                })
                .collect(),
            behaviour: Vec::new(),
            reward_by_step: (0..100)
                .map(|t| reward + 0.3 * (t as f64 / 10.0).sin() / (1.0 + k as f64))
                .collect(),
            coverage_by_step: vec![coverage; 100],
            trace: None,
        })
        .collect()
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(
        bytes.len() > 33,
        "a PNG is longer than {} bytes",
        bytes.len()
    );
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR", "the first chunk is IHDR");
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// Checks that `paths` are exactly `<stem>.png` and `<stem>.svg` for each stem, and that
/// each file looks right.
fn check(paths: &[PathBuf], dir: &Path, stems: &[&str]) {
    let expected: Vec<PathBuf> = stems
        .iter()
        .flat_map(|s| [dir.join(format!("{s}.png")), dir.join(format!("{s}.svg"))])
        .collect();
    assert_eq!(paths, expected);
    for path in paths {
        let bytes = std::fs::read(path).unwrap();
        assert!(!bytes.is_empty(), "{} is empty", path.display());
        if path.extension().unwrap() == "png" {
            assert_eq!(png_size(&bytes), FIGURE_SIZE, "{}", path.display());
        } else {
            let text = String::from_utf8(bytes).unwrap();
            let start = text.trim_start();
            assert!(
                start.starts_with("<svg") || start.starts_with("<?xml"),
                "{} starts with {:?}",
                path.display(),
                &start[..start.len().min(40)]
            );
            assert!(text.trim_end().ends_with("</svg>"), "{}", path.display());
            assert!(text.contains("<text"), "{} has text", path.display());
        }
    }
}

#[test]
fn every_figure_writes_a_png_and_an_svg() {
    let dir = temp_dir("all");
    let metrics = write_metrics(&dir, 600);
    let out = dir.join("figures");
    let paths = figures::training_curve(&metrics, &out, Some(200)).unwrap();
    check(&paths, &out, &["training_curve", "training_coverage"]);
    let svg = std::fs::read_to_string(out.join("training_curve.svg")).unwrap();
    assert!(svg.contains("learning-rate decay (episode 200)"));
    assert!(svg.contains("moving average (12 episodes)"));

    let r = results();
    check(
        &figures::reward_by_step(&r, &out).unwrap(),
        &out,
        &["reward_by_step"],
    );
    check(
        &figures::coverage_by_episode(&r, &out).unwrap(),
        &out,
        &["coverage_by_episode"],
    );
    check(&figures::energy(&r, &out).unwrap(), &out, &["energy"]);
    let svg = std::fs::read_to_string(out.join("energy.svg")).unwrap();
    for name in ["MADDPG", "Greedy", "KNN", "Random", "All-Cell-ON"] {
        assert!(svg.contains(name), "energy names {name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_decay_outside_the_episodes_draws_no_marker() {
    let dir = temp_dir("nomarker");
    let metrics = write_metrics(&dir, 30);
    figures::training_curve(&metrics, &dir, Some(5000)).unwrap();
    let svg = std::fs::read_to_string(dir.join("training_curve.svg")).unwrap();
    assert!(!svg.contains("learning-rate decay"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn same_inputs_give_the_same_svg() {
    let dir = temp_dir("determinism");
    let metrics = write_metrics(&dir, 200);
    let r = results();
    let draw_all = |out: &Path| {
        let mut paths = figures::training_curve(&metrics, out, Some(50)).unwrap();
        paths.extend(figures::reward_by_step(&r, out).unwrap());
        paths.extend(figures::coverage_by_episode(&r, out).unwrap());
        paths.extend(figures::energy(&r, out).unwrap());
        paths
            .iter()
            .filter(|p| p.extension().unwrap() == "svg")
            .map(|p| (p.file_name().unwrap().to_owned(), std::fs::read(p).unwrap()))
            .collect::<Vec<_>>()
    };
    let a = draw_all(&dir.join("a"));
    let b = draw_all(&dir.join("b"));
    assert_eq!(a.len(), 5);
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name:?} differs between two calls");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn read_metrics_parses_nan_and_names_the_bad_line() {
    let dir = temp_dir("malformed");
    let path = write_metrics(&dir, 20);
    let rows = figures::read_metrics(&path).unwrap();
    assert_eq!(rows.len(), 20);
    assert_eq!(rows[0].episode, 1);
    assert!(rows[0].critic_loss.is_nan());
    assert!(rows[8].coverage.is_nan());
    assert_eq!(rows[19].updates, 200);

    // Line 1 is the header, so the fifth episode is on line 6.
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[5] = lines[5].replacen(",", ",x", 3);
    std::fs::write(&path, lines.join("\n")).unwrap();
    match figures::read_metrics(&path) {
        Err(figures::MetricsError::Parse { line, .. }) => assert_eq!(line, 6),
        other => panic!("expected a parse error, got {other:?}"),
    }
    let message = figures::training_curve(&path, &dir, None)
        .unwrap_err()
        .to_string();
    assert!(message.contains("metrics.csv:6:"), "{message}");

    lines[5] = "5,0,0.1".to_string();
    std::fs::write(&path, lines.join("\n")).unwrap();
    let message = figures::read_metrics(&path).unwrap_err().to_string();
    assert!(
        message.contains(":6: expected 10 fields, found 3"),
        "{message}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn nothing_to_plot_is_an_error() {
    let dir = temp_dir("empty");
    let path = write_metrics(&dir, 0);
    assert!(matches!(
        figures::training_curve(&path, &dir, None),
        Err(FigureError::NoData { .. })
    ));
    assert!(matches!(
        figures::energy(&[], &dir),
        Err(FigureError::NoData { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Equal up to the ulp serde_json's default float parser may lose, NaN equal to NaN.
fn close(x: f64, y: f64) -> bool {
    (x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-12 * y.abs().max(1.0)
}

#[test]
fn eval_json_round_trips_through_read_evaluation() {
    let dir = temp_dir("evaljson");
    let r = results();
    let json = serde_json::json!({ "seed": 1, "policies": r });
    let path = dir.join("eval.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json).unwrap()).unwrap();
    let back = figures::read_evaluation(&path).unwrap();
    assert_eq!(back.len(), r.len());
    for (a, b) in back.iter().zip(&r) {
        assert_eq!(a.policy, b.policy);
        assert_eq!(a.episodes.len(), b.episodes.len());
        for (x, y) in a.episodes.iter().zip(&b.episodes) {
            assert!(close(x.coverage, y.coverage));
            assert!(close(x.uav_energy_j, y.uav_energy_j));
            assert_eq!(x.steps_with_sleeping_users, y.steps_with_sleeping_users);
        }
        assert_eq!(a.reward_by_step.len(), b.reward_by_step.len());
        for (x, y) in a.reward_by_step.iter().zip(&b.reward_by_step) {
            assert!(close(*x, *y), "{x} vs {y}");
        }
    }
    std::fs::write(&path, "{\"policies\": 3}").unwrap();
    assert!(matches!(
        figures::read_evaluation(&path),
        Err(FigureError::Evaluation { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}
