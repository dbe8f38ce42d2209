//! Config loading: defaults, files, overrides, and one error per bad field.

use uavnes_shared::config::{ConfigBuilder, ConfigError};
use uavnes_shared::{Config, Dims};

fn invalid_fields(overrides: &[&str]) -> Vec<String> {
    uavnes_testkit::invalid_fields(ConfigBuilder::new(), overrides)
}

#[test]
fn default_is_valid_with_the_scenario_dimensions() {
    let c = Config::default_scenario();
    let d = Dims::from_config(&c);
    assert_eq!(
        (d.n_uavs, d.n_cells, d.n_users, d.obs, d.state),
        (3, 21, 150, 45, 630)
    );
}

#[test]
fn every_invalid_field_gives_its_own_error() {
    assert_eq!(invalid_fields(&["uav.p_max_w=-1"]), ["uav.p_max_w"]);
    assert_eq!(invalid_fields(&["users.count=0"]), ["users.count"]);
    assert_eq!(invalid_fields(&["uav.count=0"]), ["uav.count"]);
    assert_eq!(invalid_fields(&["uav.count=40"]), ["uav.count"]);
    assert_eq!(
        invalid_fields(&["channel.bandwidth_hz=nan"]),
        ["channel.bandwidth_hz"]
    );
    assert_eq!(invalid_fields(&["maddpg.gamma=inf"]), ["maddpg.gamma"]);
    assert!(ConfigBuilder::new().set("maddpg.gamma=1").build().is_ok());
    // An n-step window fits in an episode: T = 100 steps.
    assert_eq!(invalid_fields(&["maddpg.n_step=0"]), ["maddpg.n_step"]);
    assert_eq!(invalid_fields(&["maddpg.n_step=101"]), ["maddpg.n_step"]);
    assert!(
        ConfigBuilder::new()
            .set("maddpg.n_step=100")
            .build()
            .is_ok()
    );
    // Several bad fields: one error each, in field order.
    assert_eq!(
        invalid_fields(&["uav.p_max_w=-1", "users.count=0", "replay.alpha=2.0"]),
        ["users.count", "uav.p_max_w", "replay.alpha"]
    );
}

#[test]
fn unknown_keys_are_refused() {
    let e = ConfigBuilder::new()
        .set("uav.colour=3")
        .build()
        .unwrap_err();
    assert!(matches!(e, ConfigError::Override { .. }), "{e}");
    let e = ConfigBuilder::new()
        .text("file", "[uav]\ncolour = 3\n")
        .build()
        .unwrap_err();
    assert!(
        matches!(e, ConfigError::UnknownKey { ref origin, ref key } if origin == "file" && key == "uav.colour"),
        "{e}"
    );
    let e = ConfigBuilder::new()
        .text("file", "[nonsense]\nx = 1\n")
        .build()
        .unwrap_err();
    assert!(
        matches!(e, ConfigError::UnknownKey { ref key, .. } if key == "nonsense"),
        "{e}"
    );
}

#[test]
fn malformed_toml_names_the_file() {
    let e = ConfigBuilder::new()
        .text("my.toml", "[uav\ncount = 3")
        .build()
        .unwrap_err();
    assert!(
        matches!(e, ConfigError::Syntax { ref path, .. } if path == "my.toml"),
        "{e}"
    );
    assert!(!e.to_string().contains('\n'), "one line: {e}");
}

#[test]
fn wrong_types_are_refused() {
    let e = ConfigBuilder::new()
        .set("uav.count=\"three\"")
        .build()
        .unwrap_err();
    assert!(
        matches!(e, ConfigError::Override { ref reason, .. } if reason.contains("uav.count")),
        "{e}"
    );
    let e = ConfigBuilder::new()
        .text("f.toml", "[uav]\ncount = 2.5\n")
        .build()
        .unwrap_err();
    assert!(
        matches!(e, ConfigError::WrongType { ref origin, ref key, .. } if origin == "f.toml" && key == "uav.count"),
        "{e}"
    );
    let e = ConfigBuilder::new()
        .text("f.toml", "uav = 3\n")
        .build()
        .unwrap_err();
    assert!(matches!(e, ConfigError::WrongType { .. }), "{e}");
}

#[test]
fn file_and_overrides_merge_over_defaults() {
    let c = ConfigBuilder::new()
        .text("f", "[uav]\ncount = 4\n")
        .set("cells.mode=all_on")
        .set("maddpg.actor_hidden=[64, 64]")
        .build()
        .unwrap();
    assert_eq!(c.uav.count, 4);
    assert_eq!(c.cells.mode, uavnes_shared::config::CellMode::AllOn);
    assert_eq!(c.maddpg.actor_hidden, [64, 64]);
    assert_eq!(c.users.count, 150, "untouched values keep their defaults");
}

#[test]
fn fingerprint_is_stable_and_sensitive() {
    let a = Config::default_scenario();
    let b = ConfigBuilder::new().build().unwrap();
    assert_eq!(a.fingerprint(), b.fingerprint());
    let c = ConfigBuilder::new()
        .set("uav.altitude_m=120")
        .build()
        .unwrap();
    assert_ne!(a.fingerprint(), c.fingerprint());
    // The canonical TOML round-trips to the same config.
    let d = ConfigBuilder::new()
        .text("canonical", &a.to_toml())
        .build()
        .unwrap();
    assert_eq!(a, d);
}

#[test]
fn missing_file_is_a_read_error() {
    let e = ConfigBuilder::new()
        .file(std::path::Path::new("/nonexistent/uavnes.toml"))
        .unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }), "{e}");
}

/// An option added after a release stays out of the canonical TOML while it holds its default,
/// so the runs and peers of that release keep their fingerprint; set, it counts. The default
/// config's fingerprint is pinned: a changed default is a new config and changes it, on
/// purpose (update it then).
#[test]
fn options_at_their_defaults_keep_the_fingerprint() {
    let c = Config::default_scenario();
    let text = c.to_toml();
    for key in ["n_step", "lockstep", "[lab]"] {
        assert!(
            !text.lines().any(|l| l.starts_with(key)),
            "{key} is in the canonical TOML at its default"
        );
    }
    assert_eq!(format!("{:016x}", c.fingerprint()), FINGERPRINT);
    for sets in [&["maddpg.n_step=3"][..], &["train.lockstep=false"]] {
        let mut b = ConfigBuilder::new();
        for s in sets {
            b = b.set(s);
        }
        let other = b.build().unwrap();
        assert_ne!(other.fingerprint(), c.fingerprint(), "{sets:?}");
        let back = ConfigBuilder::new()
            .text("canonical", &other.to_toml())
            .build()
            .unwrap();
        assert_eq!(back, other, "{sets:?} survives the canonical TOML");
    }
}

/// The default config's fingerprint.
const FINGERPRINT: &str = "8c5d949b7baa0d3a";

/// A binary without the lab refuses its options and presets with one line that says how to
/// get them.
#[test]
fn the_lab_options_and_presets_need_the_lab() {
    for e in [
        ConfigBuilder::new()
            .set("lab.claim=true")
            .build()
            .unwrap_err(),
        ConfigBuilder::new()
            .text("f.toml", "[lab]\nclaim = true\n")
            .build()
            .unwrap_err(),
    ] {
        assert!(matches!(e, ConfigError::NoLab { .. }), "{e}");
        assert!(e.to_string().contains("--features lab"), "{e}");
    }
    let e = ConfigBuilder::new().preset("climb").unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("unknown preset `climb`") && msg.contains("--features lab"),
        "{msg}"
    );
}
