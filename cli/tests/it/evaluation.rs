//! End-to-end tests of evaluation with the real binary: `train` ends with the
//! full table and the figures, `eval --checkpoint` reproduces its numbers and refuses what it
//! cannot evaluate, and `report` redraws everything from the files alone.
//!
//! One tiny in-process training (40 users, 30-step episodes, small networks, a few episodes)
//! makes the checkpoint every test shares; each test writes into its own directory.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::thread;
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_uavnes");

use crate::harness::TINY;

/// The same scenario as a file, for --scenario.
const TINY_TOML: &str = "[users]\ncount = 40\n[episode]\nsteps = 30\n";

const EVAL_EPISODES: &str = "3";
const POLICIES: [&str; 5] = ["maddpg", "random", "knn", "greedy", "all-on"];
const TIMEOUT: Duration = Duration::from_secs(60);

/// A fresh directory under the temp dir, unique to this process, call and moment.
fn unique_dir(tag: &str) -> PathBuf {
    let dir = crate::harness::unique_path(&format!("eval-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

struct Output {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl Output {
    fn transcript(&self) -> String {
        format!("--- stdout\n{}\n--- stderr\n{}", self.stdout, self.stderr)
    }
}

/// Runs the binary to its end, killing it past `TIMEOUT`.
fn uavnes(args: &[&str]) -> Output {
    let mut child = Command::new(EXE)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start uavnes");
    let read = |mut r: Box<dyn Read + Send>| {
        thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    };
    let out = read(Box::new(child.stdout.take().unwrap()));
    let err = read(Box::new(child.stderr.take().unwrap()));
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("uavnes {args:?} ran past {TIMEOUT:?}");
        }
        thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

fn ok(args: &[&str]) -> Output {
    let o = uavnes(args);
    assert!(
        o.status.success(),
        "uavnes {args:?} failed:\n{}",
        o.transcript()
    );
    o
}

/// A failure with a one-line error containing `want`.
fn refused(args: &[&str], want: &str) {
    let o = uavnes(args);
    assert!(
        !o.status.success(),
        "uavnes {args:?} succeeded:\n{}",
        o.transcript()
    );
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{args:?}: {}", o.transcript());
    assert!(lines[0].starts_with("uavnes: error: "), "{}", lines[0]);
    assert!(lines[0].contains(want), "{args:?}: {}", lines[0]);
}

/// The run every test uses: trained once (in process, 16 episodes), evaluated at its end.
struct Trained {
    dir: PathBuf,
    stdout: String,
}

static RUN: OnceLock<Trained> = OnceLock::new();

/// Removes the shared run when the test process exits (statics are never dropped).
extern "C" fn remove_trained_run() {
    if let Some(parent) = RUN.get().and_then(|t| t.dir.parent()) {
        let _ = std::fs::remove_dir_all(parent);
    }
}

fn trained() -> &'static Trained {
    RUN.get_or_init(|| {
        // SAFETY: registers a plain extern "C" function that takes no arguments.
        unsafe { libc::atexit(remove_trained_run) };
        let dir = unique_dir("run").join("run");
        let d = dir.display().to_string();
        let mut args = vec![
            "train",
            "--in-process",
            "--actors",
            "1",
            "--episodes",
            "16",
            "--seed",
            "7",
            "--eval-episodes",
            EVAL_EPISODES,
            "--out",
            &d,
        ];
        args.extend_from_slice(TINY);
        let o = ok(&args);
        Trained {
            dir,
            stdout: o.stdout,
        }
    })
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn eval_into(out: &Path, extra: &[&str]) -> Output {
    let run = s(&trained().dir);
    let out = s(out);
    let mut args = vec![
        "eval",
        "--checkpoint",
        &run,
        "--episodes",
        EVAL_EPISODES,
        "--out",
        &out,
    ];
    args.extend_from_slice(extra);
    ok(&args)
}

/// Rows of `eval_summary.csv` by policy, after checking its header.
fn summary(dir: &Path) -> Vec<(String, Vec<f64>)> {
    let text = std::fs::read_to_string(dir.join("eval_summary.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "policy,episodes,coverage_mean,coverage_ci95,reward_per_step,uav_energy_j,system_energy_j,energy_saving,qos_held,hover_fraction,mean_speed_mps,shared_cell_fraction"
    );
    lines
        .map(|l| {
            let mut f = l.split(',');
            let name = f.next().unwrap().to_string();
            let values = f.map(|v| v.parse::<f64>().unwrap()).collect();
            (name, values)
        })
        .collect()
}

/// Every column of every policy is there and a number; only All-Cell-ON (whose cells serve
/// everybody) has no coverage, CI and QoS figure.
fn assert_complete(dir: &Path, stdout: &str) {
    let rows = summary(dir);
    let names: Vec<&str> = rows.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, POLICIES);
    for (name, v) in &rows {
        assert_eq!(v.len(), 11, "{name}");
        assert_eq!(v[0], 3.0, "{name}: episodes");
        for (i, x) in v.iter().enumerate() {
            let not_applicable = *name == "all-on" && matches!(i, 1 | 2 | 7);
            assert_eq!(
                x.is_nan(),
                not_applicable,
                "{name}: column {} is {x}",
                i + 1
            );
        }
        if *name != "all-on" {
            assert!((0.0..=1.0).contains(&v[1]), "{name}: coverage {}", v[1]);
            assert!((0.0..=1.0).contains(&v[7]), "{name}: QoS held {}", v[7]);
            assert!(v[4] > 0.0, "{name}: UAV energy");
        }
        // How the UAVs flew applies to every policy: fractions, and a speed within v_max.
        assert!((0.0..=1.0).contains(&v[8]), "{name}: hover {}", v[8]);
        assert!(
            (0.0..=20.0 + 1e-6).contains(&v[9]),
            "{name}: speed {} m/s",
            v[9]
        );
        assert!(
            (0.0..=1.0).contains(&v[10]),
            "{name}: shared cell {}",
            v[10]
        );
    }
    let header = stdout
        .lines()
        .position(|l| l.starts_with("policy ") && l.contains("QoS held"))
        .unwrap_or_else(|| panic!("no table header in\n{stdout}"));
    let table: Vec<&str> = stdout
        .lines()
        .skip(header + 1)
        .take(POLICIES.len())
        .collect();
    for (line, p) in table.iter().zip(POLICIES) {
        assert!(line.starts_with(p), "table row {line:?}, expected {p}");
        assert!(line.contains('%'), "{line}");
    }
}

/// The PNG signature, the IHDR size, and a full decode.
fn check_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    assert!(
        bytes.len() > 33,
        "{} is {} bytes",
        path.display(),
        bytes.len()
    );
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR", "{}", path.display());
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    assert_eq!((be(16), be(20)), (1000, 600), "{}", path.display());
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()));
    assert_eq!((img.width(), img.height()), (1000, 600));
    // Not a blank page: more than a few colours.
    let rgb = img.to_rgb8();
    let mut colours: Vec<[u8; 3]> = rgb.pixels().step_by(97).map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(colours.len() > 5, "{} looks blank", path.display());
}

/// Well-formed enough: an <svg> root element that is closed at the end, with drawing in it.
fn check_svg(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap();
    let body = text.trim();
    let body = match body.strip_prefix("<?xml") {
        Some(rest) => rest[rest.find("?>").expect("closed XML declaration") + 2..].trim(),
        None => body,
    };
    assert!(
        body.starts_with("<svg"),
        "{}: root is not <svg>",
        path.display()
    );
    assert!(
        body.ends_with("</svg>"),
        "{}: <svg> not closed",
        path.display()
    );
    assert_eq!(body.matches("<svg").count(), 1, "{}", path.display());
    assert!(
        body.contains("<text") && (body.contains("<path") || body.contains("<polyline")),
        "{}: no text or lines",
        path.display()
    );
    // Every `<` opens a tag that closes with `>` before the next `<`.
    for piece in body.split('<').skip(1) {
        assert!(
            piece.contains('>'),
            "{}: unclosed tag near {piece:.40}",
            path.display()
        );
    }
}

const FIGURES: [&str; 9] = [
    "training_curve",
    "training_coverage",
    "reward_by_step",
    "coverage_by_episode",
    "energy",
    "map_maddpg",
    "map_random",
    "map_knn",
    "map_greedy",
];

#[test]
fn train_ends_with_the_full_table_and_every_figure() {
    let t = trained();
    assert_complete(&t.dir, &t.stdout);
    for stem in FIGURES {
        let png = t.dir.join(format!("{stem}.png"));
        check_png(&png);
        check_svg(&t.dir.join(format!("{stem}.svg")));
        assert_eq!(
            t.stdout
                .lines()
                .filter(|l| l.starts_with(&format!("figure {}", png.display())))
                .count(),
            1,
            "train must print {} once:\n{}",
            png.display(),
            t.stdout
        );
    }
    assert!(
        !t.dir.join("map_all-on.png").exists(),
        "no map for All-Cell-ON"
    );
    let map: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.dir.join("map.json")).unwrap()).unwrap();
    let episodes = map["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 4);
    for e in episodes {
        assert_eq!(e["steps"].as_array().unwrap().len(), 30);
        assert_eq!(e["users_xy_m"].as_array().unwrap().len(), 40);
    }
}

#[test]
fn eval_of_the_checkpoint_reproduces_the_training_evaluation() {
    let t = trained();
    let a = unique_dir("a");
    let b = unique_dir("b");
    let oa = eval_into(&a, &[]);
    assert_complete(&a, &oa.stdout);
    eval_into(&b, &[]);
    // Same checkpoint and seed (the run's, by default): the same numbers, twice, and the same
    // as the in-memory evaluation `train` ended with.
    let csv = |d: &Path| std::fs::read(d.join("eval.csv")).unwrap();
    assert_eq!(csv(&a), csv(&b));
    assert_eq!(csv(&a), csv(&t.dir));
    assert_eq!(
        std::fs::read(a.join("map.json")).unwrap(),
        std::fs::read(t.dir.join("map.json")).unwrap()
    );
    // Another seed: other episodes.
    let c = unique_dir("c");
    eval_into(&c, &["--seed", "8"]);
    assert_ne!(csv(&a), csv(&c));
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn report_redraws_everything_from_the_files_alone() {
    let t = trained();
    let dir = unique_dir("report");
    for f in ["eval.json", "map.json", "metrics.csv"] {
        std::fs::copy(t.dir.join(f), dir.join(f)).unwrap();
    }
    let o = ok(&["report", &s(&dir)]);
    assert_eq!(
        std::fs::read(dir.join("eval.csv")).unwrap(),
        std::fs::read(t.dir.join("eval.csv")).unwrap(),
        "report's eval.csv differs from train's"
    );
    assert_eq!(
        std::fs::read(dir.join("eval_summary.csv")).unwrap(),
        std::fs::read(t.dir.join("eval_summary.csv")).unwrap()
    );
    assert_complete(&dir, &o.stdout);
    for stem in FIGURES {
        check_png(&dir.join(format!("{stem}.png")));
        let svg = format!("{stem}.svg");
        check_svg(&dir.join(&svg));
        assert_eq!(
            std::fs::read(dir.join(&svg)).unwrap(),
            std::fs::read(t.dir.join(&svg)).unwrap(),
            "{svg} redrawn differently"
        );
    }
    // A file it needs is missing: one line naming it.
    std::fs::remove_file(dir.join("eval.json")).unwrap();
    refused(&["report", &s(&dir)], "eval.json is missing");
    std::fs::write(dir.join("eval.json"), "{\"seed\": 1}").unwrap();
    refused(&["report", &s(&dir)], "eval.json");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn another_scenario_is_evaluated_only_with_the_same_dimensions() {
    let t = trained();
    let run = s(&t.dir);
    let dir = unique_dir("scenario");
    // More users and longer episodes: the same observation, so the policy generalises to it.
    let same = dir.join("more_users.toml");
    std::fs::write(&same, TINY_TOML.replace("count = 40", "count = 60")).unwrap();
    let out = dir.join("out");
    let o = ok(&[
        "eval",
        "--checkpoint",
        &run,
        "--scenario",
        &s(&same),
        "--episodes",
        "2",
        "--policies",
        "maddpg,random",
        "--out",
        &s(&out),
    ]);
    assert!(
        o.stdout.lines().any(|l| l.starts_with("maddpg ")),
        "{}",
        o.stdout
    );
    let map: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("map.json")).unwrap()).unwrap();
    assert_eq!(
        map["episodes"][0]["users_xy_m"].as_array().unwrap().len(),
        60
    );
    // Another fleet, another observation: refused before anything runs.
    for (name, toml) in [
        ("four_uavs.toml", format!("{TINY_TOML}[uav]\ncount = 4\n")),
        (
            "more_slots.toml",
            format!("{TINY_TOML}[observation]\nnearest_users = 6\n"),
        ),
        ("larger.toml", format!("{TINY_TOML}[layout]\nrings = 2\n")),
    ] {
        let file = dir.join(name);
        std::fs::write(&file, toml).unwrap();
        refused(
            &["eval", "--checkpoint", &run, "--scenario", &s(&file)],
            "the checkpoint's actors were trained for 3 UAVs",
        );
    }
    refused(
        &[
            "eval",
            "--checkpoint",
            &run,
            "--set",
            "uav.count=2",
            "--episodes",
            "1",
        ],
        "this scenario has 2 UAVs",
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_directory_without_a_sound_checkpoint_is_refused() {
    let t = trained();
    let dir = unique_dir("broken");
    refused(
        &["eval", "--checkpoint", &s(&dir)],
        "is not a run directory",
    );
    refused(&["eval", "--policies", "maddpg"], "needs a trained run");
    // A copy of the run whose model file is cut in half, then one that is garbage.
    let copy = dir.join("run");
    std::fs::create_dir_all(copy.join("checkpoint")).unwrap();
    for f in ["checkpoint/state.json", "checkpoint/model.safetensors"] {
        std::fs::copy(t.dir.join(f), copy.join(f)).unwrap();
    }
    let model = copy.join("checkpoint/model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    refused(
        &["eval", "--checkpoint", &s(&copy)],
        "model.safetensors is not a readable safetensors file (truncated or corrupt)",
    );
    std::fs::write(&model, b"not a safetensors file").unwrap();
    refused(
        &["eval", "--checkpoint", &s(&copy)],
        "model.safetensors is not a readable safetensors file (truncated or corrupt)",
    );
    std::fs::remove_file(&model).unwrap();
    refused(&["eval", "--checkpoint", &s(&copy)], "model.safetensors");
    let state = copy.join("checkpoint/state.json");
    let text = std::fs::read_to_string(&state).unwrap();
    std::fs::write(&state, &text[..text.len() / 2]).unwrap();
    refused(
        &["eval", "--checkpoint", &s(&copy)],
        "state.json is not a valid checkpoint state",
    );
    refused(&["report", &s(&dir)], "eval.json is missing");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_paper_preset_sets_the_papers_budget_and_schedule() {
    let o = ok(&["config", "show", "--preset", "paper"]);
    let text = &o.stdout;
    let section = |name: &str| -> String {
        let start = text
            .find(&format!("[{name}]\n"))
            .unwrap_or_else(|| panic!("no [{name}] in\n{text}"));
        let rest = &text[start + name.len() + 3..];
        rest[..rest.find("\n[").unwrap_or(rest.len())].to_string()
    };
    assert!(
        section("train").contains("episodes = 25000"),
        "{}",
        section("train")
    );
    let m = section("maddpg");
    assert!(
        m.contains("lr_decay_episode = 5000") && m.contains("lr_decay_factor = 0.5"),
        "{m}"
    );
    assert!(section("replay").contains("beta_episodes = 25000"));
    assert!(section("noise").contains("off_after_episode = 20000"));
    // --set still wins over the preset.
    let o = ok(&[
        "config",
        "show",
        "--preset",
        "paper",
        "--set",
        "train.episodes=10",
    ]);
    assert!(o.stdout.contains("episodes = 10\n"), "{}", o.stdout);
    refused(
        &["config", "show", "--preset", "nope"],
        "unknown preset `nope` (known: paper; the lab's presets need a uavnes built with --features lab)",
    );
}

/// The lab's presets and options are refused, with how to get them, by a uavnes built without
/// the lab (its own tests check them with the lab built in).
#[test]
fn the_lab_presets_and_options_need_the_lab() {
    for preset in ["teacher", "climb"] {
        refused(
            &["config", "show", "--preset", preset],
            &format!("unknown preset `{preset}`"),
        );
    }
    refused(
        &["config", "show", "--set", "lab.claim=true"],
        "the [lab] options need a uavnes built with the lab",
    );
}

/// `bench learning` over two seeds: each seed is a real training whose evaluation the table
/// aggregates (recomputed here from the seeds' own `eval_summary.csv`), and a second run of the
/// same command reads the seeds instead of training them again.
#[test]
fn the_learning_protocol_aggregates_its_seeds_runs_and_reuses_them() {
    let out = unique_dir("learning").join("protocol");
    let o = s(&out);
    let mut args = vec![
        "bench",
        "learning",
        "--seeds",
        "3-4",
        "--in-process",
        "--actors",
        "1",
        "--episodes",
        "6",
        "--eval-episodes",
        "2",
        "--out",
        &o,
    ];
    args.extend_from_slice(TINY);
    let first = ok(&args);
    assert!(
        first.stdout.contains("a learning claim needs at least 7"),
        "{}",
        first.stdout
    );
    assert_eq!(
        first.stdout.matches(": trained;").count(),
        2,
        "{}",
        first.stdout
    );
    let json = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let learning = json(&out.join("learning.json"));
    let per_seed: Vec<Vec<(String, Vec<f64>)>> = [3, 4]
        .iter()
        .map(|s| summary(&out.join(format!("seed-{s}"))))
        .collect();
    let col = |seed: usize, policy: &str, i: usize| {
        per_seed[seed].iter().find(|(n, _)| n == policy).unwrap().1[i]
    };
    let policies = learning["policies"].as_array().unwrap();
    let names: Vec<&str> = policies
        .iter()
        .map(|p| p["policy"].as_str().unwrap())
        .collect();
    assert_eq!(names, POLICIES);
    for p in policies.iter().filter(|p| p["policy"] != "all-on") {
        let name = p["policy"].as_str().unwrap();
        // Column 1 of eval_summary.csv is the coverage mean, 3 the reward per step.
        let mean = (col(0, name, 1) + col(1, name, 1)) / 2.0;
        let got = p["coverage"]["mean"].as_f64().unwrap();
        assert!(
            (got - mean).abs() < 1e-12,
            "{name}: coverage {got} vs {mean}"
        );
        let diff = (col(0, name, 1) - col(0, "knn", 1) + col(1, name, 1) - col(1, "knn", 1)) / 2.0;
        let got = p["coverage_vs_reference"]["mean"].as_f64().unwrap();
        assert!((got - diff).abs() < 1e-12, "{name}: vs knn {got} vs {diff}");
        let reward = (col(0, name, 3) + col(1, name, 3)) / 2.0;
        let got = p["reward_per_step"]["mean"].as_f64().unwrap();
        assert!(
            (got - reward).abs() < 1e-12,
            "{name}: reward {got} vs {reward}"
        );
        assert_eq!(p["coverage"]["n"], 2, "{name}");
    }
    check_png(&out.join("learning_curve.png"));
    assert!(out.join("learning.csv").exists());
    // Again: both seeds are read, and the table is the same.
    let second = ok(&args);
    assert_eq!(
        second.stdout.matches(": read (already evaluated);").count(),
        2,
        "{}",
        second.stdout
    );
    assert_eq!(json(&out.join("learning.json")), learning);
    // The same directory with another configuration is refused, naming it.
    let mut other = args.clone();
    other.extend(["--set", "reward.w_energy=0.5"]);
    refused(&other, "use another --out");
    let _ = std::fs::remove_dir_all(out.parent().unwrap());
}

#[test]
fn the_learning_protocol_refuses_bad_seeds_in_one_line() {
    refused(&["bench", "learning", "--seeds", "5-2"], "empty");
    refused(&["bench", "learning", "--seeds", "1,1"], "twice");
}
