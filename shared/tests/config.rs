//! Config loading: defaults, files, overrides, and one error per bad field.

use uavnes_shared::config::{ConfigBuilder, ConfigError};
use uavnes_shared::dims::{PER_CLAIM, PER_CLIMB};
use uavnes_shared::{Config, Dims};

fn invalid_fields(overrides: &[&str]) -> Vec<String> {
    let mut b = ConfigBuilder::new();
    for o in overrides {
        b = b.set(o);
    }
    match b.build() {
        Err(ConfigError::Invalid(errors)) => errors.into_iter().map(|e| e.field).collect(),
        other => panic!("expected invalid fields for {overrides:?}, got {other:?}"),
    }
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
    assert_eq!(invalid_fields(&["reward.shaping=-1"]), ["reward.shaping"]);
    assert_eq!(
        invalid_fields(&["reward.shaping_margin=0"]),
        ["reward.shaping_margin"]
    );
    assert_eq!(
        invalid_fields(&["reward.shaping=1", "maddpg.gamma=1"]),
        ["reward.shaping"]
    );
    assert!(ConfigBuilder::new().set("maddpg.gamma=1").build().is_ok());
    // The afterstate moves UAVs within joint observations whose offsets are linear in a.
    assert_eq!(
        invalid_fields(&[
            "maddpg.critic_afterstate=true",
            "maddpg.critic_input=\"global_state\""
        ]),
        ["maddpg.critic_afterstate"]
    );
    assert_eq!(
        invalid_fields(&[
            "maddpg.critic_afterstate=true",
            "observation.offset_scale_m=50"
        ]),
        ["maddpg.critic_afterstate"]
    );
    assert_eq!(
        invalid_fields(&["maddpg.critic_afterstate=true", "reward.shaping=1"]),
        ["maddpg.critic_afterstate"]
    );
    // The climb works around the claimed target, on joint observations the afterstate does
    // not move it within.
    assert_eq!(
        invalid_fields(&["observation.climb=true"]),
        ["observation.climb"]
    );
    assert_eq!(
        invalid_fields(&[
            "observation.claim=true",
            "observation.climb=true",
            "maddpg.critic_afterstate=true"
        ]),
        ["observation.climb"]
    );
    let climb = ConfigBuilder::new()
        .set("observation.claim=true")
        .set("observation.climb=true")
        .build()
        .unwrap();
    let d = Dims::from_config(&climb);
    assert_eq!(d.obs, 45 + 3 + 2);
    // The parts of o_i, in the order envsim writes them: 3 + 3·2 own and partner values, 5
    // user slots of 3, 21 cell states, the claim (3), the climb (2).
    let parts = d.obs_layout();
    assert_eq!(
        (parts.users, parts.cell_states, parts.claim, parts.climb),
        (9, 24, 45, 48)
    );
    assert_eq!(parts.climb + PER_CLIMB, d.obs);
    assert_eq!(parts.claim + PER_CLAIM, parts.climb);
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

/// Options added after a release stay out of the canonical TOML while they hold their
/// defaults, so the runs and peers of that release keep their fingerprint; set, they count.
#[test]
fn options_at_their_defaults_keep_the_fingerprint() {
    let c = Config::default_scenario();
    let text = c.to_toml();
    for key in [
        "claim",
        "teacher_weight",
        "shaping",
        "shaping_margin",
        "critic_afterstate",
        "n_step",
        "climb",
    ] {
        assert!(
            !text.lines().any(|l| l.starts_with(&format!("{key} ="))),
            "{key} is in the canonical TOML at its default"
        );
    }
    // The default config's fingerprint at 321e290, the release before these options: a run
    // or checkpoint of that release still loads. A changed default is a new config and
    // changes this number, on purpose: update it then.
    assert_eq!(format!("{:016x}", c.fingerprint()), "76eda322217503c5");
    for sets in [
        &["observation.claim=true"][..],
        &["observation.claim=true", "maddpg.teacher_weight=5"],
        &["reward.shaping=1"],
        &["reward.shaping_margin=0.3"],
        &["maddpg.critic_afterstate=true"],
        &["maddpg.n_step=3"],
        &["observation.claim=true", "observation.climb=true"],
    ] {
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
