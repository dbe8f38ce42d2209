//! The lab's options: each bad one refused by name, the clashes between them refused, the
//! order of the parts they add to o_i, and a config of the lab at its defaults identical to the
//! product's.

use uavnes_shared::Config;
use uavnes_shared::config::{ConfigBuilder, ConfigError};

fn invalid_fields(overrides: &[&str]) -> Vec<String> {
    uavnes_testkit::invalid_fields(uavnes_lab::config_builder(), overrides)
}

#[test]
fn every_invalid_lab_option_is_refused_by_name() {
    assert_eq!(invalid_fields(&["lab.shaping=-1"]), ["lab.shaping"]);
    assert_eq!(
        invalid_fields(&["lab.shaping_margin=0"]),
        ["lab.shaping_margin"]
    );
    assert_eq!(
        invalid_fields(&["lab.shaping=1", "maddpg.gamma=1"]),
        ["lab.shaping"]
    );
    assert!(
        uavnes_lab::config_builder()
            .set("maddpg.gamma=1")
            .build()
            .is_ok()
    );
    // The afterstate moves UAVs within joint observations whose offsets are linear in a.
    assert_eq!(
        invalid_fields(&[
            "lab.critic_afterstate=true",
            "maddpg.critic_input=\"global_state\""
        ]),
        ["lab.critic_afterstate"]
    );
    assert_eq!(
        invalid_fields(&["lab.critic_afterstate=true", "lab.offset_scale_m=50"]),
        ["lab.critic_afterstate"]
    );
    assert_eq!(
        invalid_fields(&["lab.critic_afterstate=true", "lab.shaping=1"]),
        ["lab.critic_afterstate"]
    );
    // The climb works around the claimed target, on joint observations the afterstate does
    // not move it within.
    assert_eq!(invalid_fields(&["lab.climb=true"]), ["lab.climb"]);
    assert_eq!(
        invalid_fields(&[
            "lab.claim=true",
            "lab.climb=true",
            "lab.critic_afterstate=true"
        ]),
        ["lab.climb"]
    );
    // The learner and its settings.
    assert_eq!(invalid_fields(&["lab.algo=\"dqn\""]), ["lab.algo"]);
    assert_eq!(
        invalid_fields(&[
            "lab.option_dqn.gamma=1",
            "lab.option_dqn.max_option_steps=0",
            "lab.option_dqn.hidden=[]",
            "lab.option_dqn.eps_end=2",
            "lab.option_vdn.decision_steps=0",
            "lab.option_mappo.clip=0",
        ]),
        [
            "lab.option_dqn.gamma",
            "lab.option_dqn.eps_end",
            "lab.option_dqn.max_option_steps",
            "lab.option_vdn.decision_steps",
            "lab.option_dqn.hidden",
            "lab.option_mappo.clip"
        ]
    );
    let climb = uavnes_lab::config_builder()
        .set("lab.claim=true")
        .set("lab.climb=true")
        .build()
        .unwrap();
    // The parts of o_i, in the order they are written: 3 + 3·2 own and partner values, 5
    // user slots of 3, 21 cell states, the claim (3), the climb (2).
    let obs = uavnes_lab::env_spec(&climb).obs;
    let parts: Vec<(&str, std::ops::Range<usize>)> = obs.parts().collect();
    assert_eq!(
        parts,
        [
            ("own", 0..3),
            ("partners", 3..9),
            ("user_slots", 9..24),
            ("cell_states", 24..45),
            ("claim", 45..48),
            ("climb", 48..50),
        ]
    );
}

/// With every lab option at its default, a config is the product's: the same value and
/// fingerprint, no `[lab]` table; set, an option is in the canonical TOML and round-trips.
#[test]
fn the_lab_at_its_defaults_is_the_product() {
    let product = Config::default_scenario();
    let lab = uavnes_lab::config_builder().build().unwrap();
    assert_eq!(lab, product);
    assert!(lab.lab.is_none());
    let explicit = uavnes_lab::config_builder()
        .set("lab.claim=false")
        .build()
        .unwrap();
    assert_eq!(explicit.fingerprint(), product.fingerprint());
    let set = uavnes_lab::config_builder()
        .set("lab.shaping=1")
        .build()
        .unwrap();
    assert_ne!(set.fingerprint(), product.fingerprint());
    assert!(set.to_toml().contains("[lab]"));
    let back = uavnes_lab::config_builder()
        .text("canonical", &set.to_toml())
        .build()
        .unwrap();
    assert_eq!(back, set);
    // The product refuses it.
    let e = ConfigBuilder::new()
        .text("canonical", &set.to_toml())
        .build()
        .unwrap_err();
    assert!(matches!(e, ConfigError::NoLab { .. }), "{e}");
}
