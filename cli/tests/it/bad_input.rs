//! Bad input to the real binary (the `uavnes` CLI): a malformed, truncated or
//! inconsistent config, a bad `--set` or flag, a damaged checkpoint or a directory that is not a
//! run, each give a non-zero exit and exactly one stderr line that names the problem, never a
//! panic, and leave the run directory as it was (not created, or byte-identical). A rogue
//! process sending malformed batches to a running training is dropped and counted per cause
//! while training goes on. A diverging run stops after `train.max_nonfinite` refused updates.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use uavnes_shared::config::{ConfigBuilder, DEFAULT_TOML};

const EXE: &str = env!("CARGO_BIN_EXE_uavnes");

use crate::harness::{Proc, TINY};

/// A fresh, unique path under the temp dir (not created).
fn unique(tag: &str) -> PathBuf {
    crate::harness::unique_path(&format!("bad-{tag}"))
}

fn run(args: &[&str]) -> Output {
    Command::new(EXE)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("start uavnes")
}

/// Asserts the refusal contract and returns the one stderr line.
fn refused(args: &[&str]) -> String {
    let out = run(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        !out.status.success(),
        "{args:?} succeeded\n--- stdout\n{stdout}\n--- stderr\n{stderr}"
    );
    assert!(
        out.status.code().is_some(),
        "{args:?} died of a signal: {:?}",
        out.status
    );
    assert!(
        !stderr.contains("panicked") && !stdout.contains("panicked"),
        "{args:?} panicked:\n{stderr}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "{args:?}: stderr is not one line:\n{stderr}"
    );
    assert!(
        lines[0].starts_with("uavnes: error: "),
        "{args:?}: {}",
        lines[0]
    );
    lines[0].to_string()
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

/// `config show`, `train` (in process and over processes) and `eval` with one bad config file:
/// each refuses with a line containing `needle`, and `train --out` creates nothing.
fn refused_everywhere(file: &str, needle: &str) {
    let l = refused(&["config", "show", "--config", file]);
    assert!(l.contains(needle), "config show: {l}");
    for in_process in [false, true] {
        let out = unique("out");
        let o = out.display().to_string();
        let mut args = vec!["train", "--config", file, "--out", &o];
        if in_process {
            args.push("--in-process");
        }
        let l = refused(&args);
        assert!(l.contains(needle), "train: {l}");
        assert!(!out.exists(), "train created {o} for a refused config");
    }
    let l = refused(&["eval", "--config", file, "--episodes", "1"]);
    assert!(l.contains(needle), "eval: {l}");
}

#[test]
fn bad_config_files_are_refused_in_one_line_by_every_command() {
    let dir = unique("cfg");
    let cases: &[(&str, &str, &str)] = &[
        ("malformed.toml", "[uav\ncount = 3\n", "malformed.toml"),
        ("dup.toml", "[uav]\ncount = 3\ncount = 4\n", "dup.toml"),
        ("unknown.toml", "[uav]\ncolour = 3\n", "uav.colour"),
        ("unknown_table.toml", "[frobnicate]\nx = 1\n", "frobnicate"),
        ("wrong_type.toml", "[uav]\ncount = \"three\"\n", "uav.count"),
        ("nan.toml", "[maddpg]\ngamma = nan\n", "maddpg.gamma"),
        ("inf.toml", "[uav]\np_max_w = inf\n", "uav.p_max_w"),
        ("range.toml", "[replay]\nalpha = 1.5\n", "replay.alpha"),
        ("negative.toml", "[uav]\ncount = -1\n", "uav.count"),
        (
            "hidden_empty.toml",
            "[maddpg]\nactor_hidden = []\n",
            "maddpg.actor_hidden",
        ),
        (
            "hidden_zero.toml",
            "[maddpg]\ncritic_hidden = [64, 0]\n",
            "maddpg.critic_hidden[1]",
        ),
        (
            "batch.toml",
            "[maddpg]\nbatch_size = 100000\n",
            "maddpg.batch_size",
        ),
        (
            "deadlock.toml",
            "[rate_limiter]\nerror_buffer = 10.0\n",
            "rate_limiter.error_buffer",
        ),
        ("slots.toml", "[ipc]\nmax_actors = 40\n", "ipc.max_actors"),
        (
            "nonfinite.toml",
            "[train]\nmax_nonfinite = 0\n",
            "train.max_nonfinite",
        ),
    ];
    for (name, text, needle) in cases {
        let f = write(&dir, name, text.as_bytes());
        refused_everywhere(&f, needle);
    }
    let missing = dir.join("missing.toml").display().to_string();
    refused_everywhere(&missing, "missing.toml");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A "config" that is a device or a pipe, or larger than 1 MiB, is refused before it is read
/// (reading `/dev/zero` would never end), by every command, and nothing is written.
#[test]
fn configs_that_are_not_files_or_too_large_are_refused_before_reading() {
    refused_everywhere("/dev/zero", "config file /dev/zero is not a regular file");
    let dir = unique("big");
    let big = write(&dir, "big.toml", &vec![b'#'; (1 << 20) + 1]);
    refused_everywhere(&big, "more than the 1 MiB a config may be");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `train --episodes 0` is refused by the command line, before anything is written.
#[test]
fn training_zero_episodes_is_refused_before_anything_is_written() {
    let out = unique("zero");
    let o = out.display().to_string();
    let out_status = run(&["train", "--episodes", "0", "--out", &o]);
    assert_eq!(out_status.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out_status.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--episodes"), "{stderr}");
    assert!(!out.exists(), "{} was created", out.display());
}

#[test]
fn truncated_config_files_are_refused_or_accepted_never_panic() {
    let dir = unique("cut");
    let bytes = DEFAULT_TOML.as_bytes();
    // Byte offsets, some inside a multi-byte character (Δ in the first lines: invalid UTF-8).
    let delta = DEFAULT_TOML.find('Δ').expect("the default has a Δ");
    let mut cuts = vec![
        1,
        7,
        20,
        delta + 1,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 2,
    ];
    cuts.extend((1..12).map(|k| k * bytes.len() / 12 + 3));
    // Cuts right after `key = ` and inside a quoted string: never valid TOML, wherever the
    // spread cuts above happen to land as the file changes.
    let after_eq: Vec<usize> = DEFAULT_TOML
        .match_indices("= ")
        .step_by(9)
        .map(|(i, _)| i + 2)
        .take(6)
        .collect();
    let in_string: Vec<usize> = DEFAULT_TOML
        .match_indices("= \"")
        .take(3)
        .map(|(i, _)| i + 4)
        .collect();
    let certain = after_eq.len() + in_string.len();
    assert_eq!(certain, 9, "the default has enough values to cut");
    cuts.extend(after_eq);
    cuts.extend(in_string);
    let mut refusals = 0;
    for cut in cuts {
        let f = write(&dir, &format!("cut{cut}.toml"), &bytes[..cut]);
        let out = run(&["config", "show", "--config", &f]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "cut {cut}: {stderr}");
        if !out.status.success() {
            refusals += 1;
            let l = refused(&["config", "show", "--config", &f]);
            assert!(l.contains(&format!("cut{cut}.toml")), "cut {cut}: {l}");
        }
    }
    assert!(
        refusals >= certain,
        "only {refusals} truncations refused, {certain} of them cut a value"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_overrides_and_flags_are_one_line() {
    for (set, needle) in [
        ("uav.count", "key=value"),
        ("nope.x=1", "nope"),
        ("uav.count=abc", "uav.count"),
        ("uav.count=2.5", "uav.count"),
        ("maddpg.gamma=nan", "maddpg.gamma"),
        ("maddpg.actor_hidden=[0]", "maddpg.actor_hidden[0]"),
    ] {
        let l = refused(&["config", "show", "--set", set]);
        assert!(l.contains(needle), "--set {set}: {l}");
        let out = unique("set");
        let o = out.display().to_string();
        let l = refused(&["train", "--in-process", "--out", &o, "--set", set]);
        assert!(l.contains(needle), "train --set {set}: {l}");
        assert!(!out.exists());
    }
    for args in [
        &["train", "--bogus"][..],
        &["train", "--actors", "many"],
        &["train", "--episodes", "-3"],
        &["eval", "--episodes"],
        &["frobnicate"],
        &["config", "show", "--config"],
        &["train", "--resume", "x", "--out", "y"],
        &["train", "--learner-threads", "0"],
    ] {
        let l = refused(args);
        assert_eq!(
            run(args).status.code(),
            Some(2),
            "{args:?}: usage errors exit 2"
        );
        assert!(
            l.contains("(usage: uavnes") || l.ends_with("(try --help)"),
            "{args:?}: {l}"
        );
    }
    // A learner of the lab, asked of a build without it, names the feature that has it.
    #[cfg(not(feature = "lab"))]
    {
        let out = unique("algo");
        let o = out.display().to_string();
        let l = refused(&["train", "--algo", "option_dqn", "--out", &o]);
        assert!(l.contains("--features lab"), "{l}");
        assert!(!out.exists());
    }
    // --actors over ipc.max_actors is refused before the run directory is created.
    let out = unique("actors");
    let o = out.display().to_string();
    let l = refused(&["train", "--actors", "99", "--out", &o]);
    assert!(l.contains("ipc.max_actors"), "{l}");
    assert!(!out.exists());
}

// --- checkpoints ------------------------------------------------------------------------------

/// A finished 2-episode in-process run, made once for every checkpoint test.
fn trained_run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = unique("trained");
        let d = dir.display().to_string();
        let mut args = vec![
            "train",
            "--in-process",
            "--actors",
            "1",
            "--episodes",
            "2",
            "--eval-episodes",
            "0",
            "--out",
            &d,
        ];
        args.extend_from_slice(TINY);
        let out = run(&args);
        assert!(
            out.status.success(),
            "training the reference run failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(dir.join("checkpoint/model.safetensors").exists());
        dir
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}

/// Every file under `dir` with its bytes (FNV-1a; a change of any byte shows).
fn tree_hash(dir: &Path) -> BTreeMap<PathBuf, (u64, u64)> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, (u64, u64)>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                walk(root, &p, out);
            } else {
                let b = std::fs::read(&p).unwrap();
                let h = uavnes_shared::config::fnv1a64(&b);
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    (b.len() as u64, h),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// `train --resume dir` is refused with a line containing `needle`, and `dir` is unchanged.
fn resume_refused(dir: &Path, needle: &str) {
    let before = tree_hash(dir);
    let d = dir.display().to_string();
    let l = refused(&[
        "train",
        "--in-process",
        "--resume",
        &d,
        "--eval-episodes",
        "0",
    ]);
    assert!(l.contains(needle), "{}: {l}", dir.display());
    assert_eq!(tree_hash(dir), before, "{} changed", dir.display());
    // Over processes too (the transport is chosen after the checkpoint is read).
    let l = refused(&["train", "--resume", &d, "--eval-episodes", "0"]);
    assert!(l.contains(needle), "{}: {l}", dir.display());
    assert_eq!(tree_hash(dir), before, "{} changed", dir.display());
}

/// A copy of the trained run, with `damage` done to it.
fn damaged(tag: &str, damage: impl FnOnce(&Path)) -> PathBuf {
    let dir = unique(tag);
    copy_dir(trained_run(), &dir);
    damage(&dir);
    dir
}

/// The safetensors header of `model`: (JSON, data after it).
fn st_split(model: &[u8]) -> (serde_json::Map<String, serde_json::Value>, Vec<u8>) {
    let n = u64::from_le_bytes(model[..8].try_into().unwrap()) as usize;
    let header = serde_json::from_slice(&model[8..8 + n]).unwrap();
    (header, model[8 + n..].to_vec())
}

fn st_join(header: &serde_json::Map<String, serde_json::Value>, data: &[u8]) -> Vec<u8> {
    let mut h = serde_json::to_vec(header).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(data);
    out
}

fn edit_model(
    dir: &Path,
    f: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>, &mut Vec<u8>),
) {
    let p = dir.join("checkpoint/model.safetensors");
    let (mut h, mut data) = st_split(&std::fs::read(&p).unwrap());
    f(&mut h, &mut data);
    std::fs::write(p, st_join(&h, &data)).unwrap();
}

fn edit_state(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("checkpoint/state.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn truncated_or_corrupt_model_files_are_refused_and_the_run_is_untouched() {
    let len = std::fs::metadata(trained_run().join("checkpoint/model.safetensors"))
        .unwrap()
        .len() as usize;
    for cut in [0, 4, 8, 100, len / 2, len - 1] {
        let dir = damaged("trunc", |d| {
            let p = d.join("checkpoint/model.safetensors");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..cut]).unwrap();
        });
        resume_refused(&dir, "model.safetensors");
        let _ = std::fs::remove_dir_all(&dir);
    }
    // Garbage in the header (its length field, then its JSON).
    for (at, byte) in [(3usize, 0x7fu8), (9, b'{'), (20, 0xff)] {
        let dir = damaged("garbage", |d| {
            let p = d.join("checkpoint/model.safetensors");
            let mut b = std::fs::read(&p).unwrap();
            b[at] = byte;
            std::fs::write(&p, &b).unwrap();
        });
        resume_refused(&dir, "model.safetensors");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn tensors_of_the_wrong_shape_or_dtype_missing_or_non_finite_are_named() {
    // Shape transposed (same size, so only our check can see it).
    let dir = damaged("shape", |d| {
        edit_model(d, |h, _| {
            let t = h.get_mut("agents.0.critic.0.weight").unwrap();
            let shape = t["shape"].as_array().unwrap().clone();
            t["shape"] = serde_json::json!([shape[1], shape[0]]);
        })
    });
    resume_refused(&dir, "agents.0.critic.0.weight");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = damaged("dtype", |d| {
        edit_model(d, |h, _| {
            h.get_mut("agents.1.actor.0.bias").unwrap()["dtype"] = "I32".into();
        })
    });
    resume_refused(&dir, "agents.1.actor.0.bias");
    let _ = std::fs::remove_dir_all(&dir);
    // Missing: drop the tensor stored last, and its bytes.
    let dir = damaged("missing", |d| {
        edit_model(d, |h, data| {
            let (name, start) = h
                .iter()
                .filter(|(k, _)| *k != "__metadata__")
                .map(|(k, v)| (k.clone(), v["data_offsets"][0].as_u64().unwrap()))
                .max_by_key(|(_, s)| *s)
                .unwrap();
            h.remove(&name);
            data.truncate(start as usize);
        })
    });
    resume_refused(&dir, "is missing");
    let _ = std::fs::remove_dir_all(&dir);
    // NaN bytes in a tensor.
    let dir = damaged("nan", |d| {
        edit_model(d, |h, data| {
            let at = h["agents.0.actor.0.weight"]["data_offsets"][0]
                .as_u64()
                .unwrap() as usize;
            data[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        })
    });
    resume_refused(&dir, "non-finite");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_state_of_another_config_or_version_or_no_run_at_all_is_refused() {
    // Another config under the same fingerprint: the stored config was edited.
    let dir = damaged("fp", |d| {
        edit_state(d, |v| {
            let t = v["config_toml"]
                .as_str()
                .unwrap()
                .replace("count = 40", "count = 41");
            v["config_toml"] = t.into();
        })
    });
    resume_refused(&dir, "was made with config");
    let _ = std::fs::remove_dir_all(&dir);
    // The state (and fingerprint) of a run with other dimensions next to this run's tensors.
    let dir = damaged("dims", |d| {
        edit_state(d, |v| {
            let toml = v["config_toml"].as_str().unwrap();
            let other = ConfigBuilder::new()
                .text("t", toml)
                .set("maddpg.critic_hidden=[48]")
                .build()
                .unwrap();
            v["config_toml"] = other.to_toml().into();
            v["config_fingerprint"] = format!("{:016x}", other.fingerprint()).into();
        })
    });
    resume_refused(&dir, "agents.0.critic");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = damaged("version", |d| {
        edit_state(d, |v| v["format_version"] = 99.into())
    });
    resume_refused(&dir, "format version 99");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = damaged("state", |d| {
        let p = d.join("checkpoint/state.json");
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    });
    resume_refused(&dir, "state.json");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = damaged("badcfg", |d| {
        edit_state(d, |v| v["config_toml"] = "[uav]\ncount = 0\n".into())
    });
    resume_refused(&dir, "uav.count");
    let _ = std::fs::remove_dir_all(&dir);
    // Not a run: a directory with other files, an empty one, and none.
    let dir = unique("notarun");
    write(&dir, "notes.txt", b"hello");
    resume_refused(&dir, "is not a run directory");
    let _ = std::fs::remove_dir_all(&dir);
    // A run of a lab learner (its network only) is named as such.
    let dir = unique("option-run");
    write(&dir, "policy.safetensors", b"");
    resume_refused(&dir, "a learner other than MADDPG");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = unique("empty");
    std::fs::create_dir_all(&dir).unwrap();
    resume_refused(&dir, "is not a run directory");
    let _ = std::fs::remove_dir_all(&dir);
    let dir = unique("none");
    let d = dir.display().to_string();
    let l = refused(&["train", "--in-process", "--resume", &d]);
    assert!(l.contains("does not exist"), "{l}");
    assert!(!dir.exists());
}

// --- numerical health -------------------------------------------------------------------------

#[test]
fn a_diverging_run_stops_after_max_nonfinite_refused_updates() {
    let dir = unique("diverge");
    let d = dir.display().to_string();
    let mut args = vec![
        "train",
        "--in-process",
        "--actors",
        "1",
        "--episodes",
        "100000",
        "--eval-episodes",
        "0",
        "--out",
        &d,
    ];
    args.extend_from_slice(TINY);
    // An absurd learning rate: the first step throws the critic to ±1e38, its next loss
    // overflows, and every update after that is refused.
    args.extend_from_slice(&[
        "--set",
        "maddpg.critic_lr=1e38",
        "--set",
        "train.max_nonfinite=3",
    ]);
    let out = run(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a diverged run succeeded:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    let warnings: Vec<&&str> = lines
        .iter()
        .filter(|l| l.starts_with("uavnes: warning: update "))
        .collect();
    assert_eq!(
        warnings.len(),
        3,
        "one warning per refused update:\n{stderr}"
    );
    assert!(
        warnings
            .iter()
            .all(|w| w.contains("(episode ") && w.contains("refused")),
        "{stderr}"
    );
    let last = lines.last().unwrap();
    assert!(
        last.starts_with("uavnes: error: ")
            && last.contains("3 non-finite updates refused (train.max_nonfinite = 3)")
            && last.contains("checkpointed in"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// --- wire: a rogue process ---------------------------------------------------------------------

fn inspect(run: &str) -> serde_json::Value {
    let out = run_cmd(&["inspect", "--run", run, "--json"]);
    assert!(
        out.status.success(),
        "inspect: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("inspect --json prints JSON")
}

fn run_cmd(args: &[&str]) -> Output {
    run(args)
}

#[test]
fn malformed_batches_from_a_rogue_process_are_dropped_and_counted_by_cause() {
    let dir = unique("rogue");
    let d = dir.display().to_string();
    let id = format!(
        "rogue{}-{}",
        std::process::id(),
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .subsec_micros()
    );
    let mut args = vec![
        "train",
        "--run",
        &id,
        "--out",
        &d,
        "--actors",
        "1",
        "--episodes",
        "1000000",
        "--eval-episodes",
        "0",
    ];
    args.extend_from_slice(TINY);
    let mut learner = Proc::spawn(&args);
    assert!(
        learner
            .wait_line(Duration::from_secs(60), |l| l.starts_with("actor 0 ")
                && l.contains(" joined;"))
            .is_some(),
        "actor 0 did not join:\n{}",
        learner.transcript()
    );
    let config = dir.join("config.toml").display().to_string();
    let mut rogue = Proc::spawn_exe(
        &crate::harness::rogue_publisher(),
        &["--run", &id, "--config", &config, "--id", "1"],
        |_| {},
    );
    let st = rogue
        .wait_exit(Duration::from_secs(60))
        .expect("the rogue exits");
    assert!(st.success(), "rogue failed:\n{}", rogue.transcript());
    let sent: serde_json::Value =
        serde_json::from_str(rogue.stdout().last().expect("the rogue's report")).unwrap();
    let total: u64 = sent["rejected"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert!(
        total >= 9,
        "the rogue delivered only {total} malformed batches: {sent}"
    );
    // The learner counts each cause and keeps training.
    let start = Instant::now();
    let (first, snap) = loop {
        let s = inspect(&id);
        let by_cause = &s["batches_rejected_by_cause"];
        let matches = sent["rejected"]
            .as_object()
            .unwrap()
            .iter()
            .all(|(cause, n)| by_cause[cause] == *n);
        if matches && s["rows_nonfinite"] == sent["nonfinite_rows"] {
            break (s["updates"].as_u64().unwrap(), s);
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "counts never matched: sent {sent}, learner {s}\n{}",
            learner.transcript()
        );
    };
    assert_eq!(snap["batches_rejected"].as_u64().unwrap(), total, "{snap}");
    let start = Instant::now();
    loop {
        let s = inspect(&id);
        if s["updates"].as_u64().unwrap() > first + 20 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "training stopped after the rogue: {s}\n{}",
            learner.transcript()
        );
    }
    // SIGINT ends the run; the learner neither crashed nor panicked.
    learner.signal(libc::SIGINT);
    let st = learner
        .wait_exit(Duration::from_secs(30))
        .expect("learner exits on SIGINT");
    assert!(st.code().is_some(), "learner died of a signal: {st:?}");
    let t = learner.transcript();
    assert!(!t.contains("panicked"), "{t}");
    assert!(t.contains("rejected a batch of actor 1"), "{t}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("ipc_summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ipc"]["batches_rejected"].as_u64().unwrap(), total);
    assert_eq!(
        summary["learner"]["rows_nonfinite"], sent["nonfinite_rows"],
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
