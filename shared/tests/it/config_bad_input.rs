//! Bad configuration input: every kind is refused with one line that names the key (or the
//! file), never a panic. Walks the default tree so that a field added later is covered too.

use proptest::prelude::*;
use toml::{Table, Value};
use uavnes_shared::config::{ConfigBuilder, ConfigError, DEFAULT_TOML};

fn defaults() -> Table {
    DEFAULT_TOML.parse().unwrap()
}

/// Every leaf `(path, value)` of the default tree outside arrays.
fn leaves(t: &Table, prefix: &str, out: &mut Vec<(String, Value)>) {
    for (k, v) in t {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Table(t) => leaves(t, &path, out),
            v => out.push((path, v.clone())),
        }
    }
}

fn tables(t: &Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in t {
        if let Value::Table(t) = v {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            out.push(path.clone());
            tables(t, &path, out);
        }
    }
}

fn one_line(e: &ConfigError) -> String {
    let s = e.to_string();
    assert!(!s.contains('\n'), "not one line: {s:?}");
    assert!(!s.is_empty());
    s
}

/// `path = value` as a TOML file (nested tables as dotted keys).
fn file_setting(path: &str, value: &str) -> String {
    let (table, key) = path.rsplit_once('.').expect("every leaf is in a table");
    format!("[{table}]\n{key} = {value}\n")
}

#[test]
fn every_float_refuses_nan_and_infinities_by_name() {
    let mut all = Vec::new();
    leaves(&defaults(), "", &mut all);
    let floats: Vec<String> = all
        .into_iter()
        .filter(|(_, v)| matches!(v, Value::Float(_)))
        .map(|(p, _)| p)
        .collect();
    assert!(floats.len() > 50, "{} float fields", floats.len());
    for path in &floats {
        for bad in ["nan", "inf", "-inf"] {
            let e = ConfigBuilder::new()
                .set(&format!("{path}={bad}"))
                .build()
                .expect_err(&format!("{path}={bad} accepted"));
            match &e {
                ConfigError::Invalid(errors) => assert!(
                    errors.iter().any(|f| &f.field == path),
                    "{path}={bad}: the error does not name the field: {e}"
                ),
                other => panic!("{path}={bad}: {other}"),
            }
            one_line(&e);
        }
    }
}

#[test]
fn unknown_keys_are_named_with_their_file_at_every_level() {
    let mut paths = vec![String::new()];
    tables(&defaults(), "", &mut paths);
    for table in paths {
        let text = if table.is_empty() {
            "bogus_key = 1\n".to_string()
        } else {
            format!("[{table}]\nbogus_key = 1\n")
        };
        let e = ConfigBuilder::new()
            .text("user.toml", &text)
            .build()
            .expect_err(&format!("bogus key in [{table}] accepted"));
        let line = one_line(&e);
        assert!(line.contains("bogus_key"), "[{table}]: {line}");
        assert!(line.contains("user.toml"), "[{table}]: {line}");
    }
    // The same through --set.
    let e = ConfigBuilder::new()
        .set("replay.bogus_key=1")
        .build()
        .unwrap_err();
    assert!(one_line(&e).contains("replay.bogus_key"), "{e}");
}

#[test]
fn every_leaf_refuses_a_value_of_another_type_by_name() {
    let mut all = Vec::new();
    leaves(&defaults(), "", &mut all);
    for (path, v) in all {
        let wrong = match v {
            Value::String(_) => "1",
            Value::Array(_) => "\"x\"",
            _ => "\"not a number\"",
        };
        // A string field that takes any word (a name) accepts "1" as a string, but not 1.
        let e = ConfigBuilder::new()
            .text("user.toml", &file_setting(&path, wrong))
            .build()
            .expect_err(&format!("{path} = {wrong} accepted"));
        let line = one_line(&e);
        assert!(
            line.contains(path.rsplit('.').next().unwrap()),
            "{path}: {line}"
        );
        let e = ConfigBuilder::new()
            .set(&format!("{path}={wrong}"))
            .build()
            .expect_err(&format!("--set {path}={wrong} accepted"));
        assert!(one_line(&e).contains(&path), "{path}: {e}");
    }
}

#[test]
fn truncated_config_files_never_panic_and_errors_are_one_line() {
    // Cut the full default file at every character boundary and load it as a user's file.
    let mut refused = 0;
    for cut in (0..DEFAULT_TOML.len()).filter(|&i| DEFAULT_TOML.is_char_boundary(i)) {
        match ConfigBuilder::new()
            .text("cut.toml", &DEFAULT_TOML[..cut])
            .build()
        {
            Ok(_) => {}
            Err(e) => {
                refused += 1;
                let line = one_line(&e);
                if matches!(e, ConfigError::Syntax { .. }) {
                    assert!(line.contains("cut.toml"), "{line}");
                }
            }
        }
    }
    // A cut in the middle of a key or a value is a syntax or type error.
    assert!(refused > 100, "only {refused} cuts refused");
}

#[test]
fn malformed_toml_is_a_syntax_error_naming_the_file() {
    for text in [
        "[uav\ncount = 3",
        "[uav]\ncount = ",
        "[uav]\ncount = 3\ncount = 4\n",
        "[uav]]\n",
        "= 3\n",
        "[uav]\ncount = [1, 2\n",
        "[uav]\ncount = \"3\n",
        "\u{0}\u{1}binary",
    ] {
        let e = ConfigBuilder::new()
            .text("bad.toml", text)
            .build()
            .expect_err(text);
        assert!(
            matches!(e, ConfigError::Syntax { ref path, .. } if path == "bad.toml"),
            "{text:?}: {e}"
        );
        one_line(&e);
    }
}

fn refused_field(sets: &[&str]) -> Vec<String> {
    let mut b = ConfigBuilder::new();
    for s in sets {
        b = b.set(s);
    }
    match b.build() {
        Err(ConfigError::Invalid(errors)) => errors.into_iter().map(|e| e.field).collect(),
        Err(e) => panic!("{sets:?}: {e}"),
        Ok(_) => panic!("{sets:?} accepted"),
    }
}

#[test]
fn out_of_range_and_inconsistent_values_name_the_field() {
    let cases: &[(&[&str], &str)] = &[
        (&["maddpg.gamma=1.5"], "maddpg.gamma"),
        (&["replay.alpha=-0.1"], "replay.alpha"),
        (&["uav.count=0"], "uav.count"),
        (&["uav.count=17"], "uav.count"),
        (&["layout.rings=9"], "layout.rings"),
        (&["maddpg.actor_hidden=[]"], "maddpg.actor_hidden"),
        (&["maddpg.critic_hidden=[64, 0]"], "maddpg.critic_hidden[1]"),
        (&["maddpg.batch_size=0"], "maddpg.batch_size"),
        // batch larger than what the replay holds before sampling starts
        (&["maddpg.batch_size=100000"], "maddpg.batch_size"),
        (
            &[
                "replay.capacity=1000",
                "rate_limiter.min_size_to_sample=2000",
            ],
            "rate_limiter.min_size_to_sample",
        ),
        (
            &[
                "replay.capacity=32",
                "ipc.batch_rows=64",
                "rate_limiter.min_size_to_sample=32",
                "maddpg.batch_size=32",
            ],
            "ipc.batch_rows",
        ),
        (
            &["ipc.batch_rows=1", "train.envs_per_actor=2"],
            "ipc.batch_rows",
        ),
        (&["ipc.max_actors=17"], "ipc.max_actors"),
        (
            &["ipc.peer_timeout_ms=100", "ipc.heartbeat_ms=200"],
            "ipc.peer_timeout_ms",
        ),
        // the rate limiter could deadlock: no insert and no sample allowed at some diff
        (
            &["rate_limiter.error_buffer=10"],
            "rate_limiter.error_buffer",
        ),
        // with block, whole batches of 64 rows x 32 samples per insert never fit
        (
            &[
                "rate_limiter.error_buffer=1000",
                "rate_limiter.on_full=\"block\"",
            ],
            "rate_limiter.error_buffer",
        ),
        (&["train.max_nonfinite=0"], "train.max_nonfinite"),
        (
            &["traffic.surge_factor_min=5", "traffic.surge_factor_max=2"],
            "traffic.surge_factor_max",
        ),
        (&["layout.boresights_deg=[]"], "layout.boresights_deg"),
    ];
    for (sets, field) in cases {
        let fields = refused_field(sets);
        assert!(
            fields.iter().any(|f| f == field),
            "{sets:?}: refused {fields:?}, not {field}"
        );
    }
    // The deadlock-free boundary itself is accepted.
    ConfigBuilder::new()
        .set("rate_limiter.on_full=\"drop\"")
        .set("rate_limiter.error_buffer=1000")
        .build()
        .unwrap();
}

#[test]
fn bad_overrides_are_named() {
    for (given, needle) in [
        ("uav.count", "key=value"),
        ("=3", "empty key"),
        ("uav.count.x=3", "not a table"),
        ("nope.count=3", "nope"),
        ("uav.count=-1", "uav.count"),
        ("uav.count=3.5", "uav.count"),
    ] {
        let e = ConfigBuilder::new().set(given).build().expect_err(given);
        let line = one_line(&e);
        assert!(line.contains(needle), "{given}: {line}");
    }
}

/// A valid default with `n` random single-character edits.
fn mutated() -> impl Strategy<Value = String> {
    let chars: Vec<char> = DEFAULT_TOML.chars().collect();
    let n = chars.len();
    proptest::collection::vec(
        (
            0..n,
            prop_oneof![
                Just(None),
                proptest::char::any().prop_map(Some),
                proptest::sample::select(vec!['[', ']', '=', '"', '\n', '.', '#', ',', '0', 'x'])
                    .prop_map(Some),
            ],
        ),
        1..6,
    )
    .prop_map(move |edits| {
        let mut c = chars.clone();
        for (at, with) in edits {
            let at = at.min(c.len().saturating_sub(1));
            match with {
                None if !c.is_empty() => {
                    c.remove(at);
                }
                None => {}
                Some(ch) => c[at] = ch,
            }
        }
        c.into_iter().collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,200}") {
        if let Err(e) = ConfigBuilder::new().text("fuzz.toml", &text).build() {
            one_line(&e);
        }
    }

    #[test]
    fn mutated_valid_toml_never_panics(text in mutated()) {
        match ConfigBuilder::new().text("fuzz.toml", &text).build() {
            // Whatever is accepted is valid.
            Ok(c) => prop_assert!(c.validate().is_empty()),
            Err(e) => { one_line(&e); }
        }
    }

    #[test]
    fn arbitrary_overrides_never_panic(
        key in prop_oneof![
            "[a-z_.]{0,30}",
            proptest::sample::select(vec![
                "uav.count", "maddpg.gamma", "maddpg.actor_hidden", "replay.alpha",
                "maddpg.lr_decay_episode", "cells.mode", "traffic.classes", "train",
            ]).prop_map(String::from),
        ],
        value in prop_oneof![
            ".{0,20}",
            proptest::sample::select(vec![
                "nan", "inf", "-inf", "-1", "0", "1e308", "18446744073709551616", "[]", "[0]",
                "{}", "{kind = \"cosine\"}", "\"\"", "true", "[[1]]",
            ]).prop_map(String::from),
        ],
    ) {
        if let Err(e) = ConfigBuilder::new().set(&format!("{key}={value}")).build() {
            one_line(&e);
        }
    }
}
