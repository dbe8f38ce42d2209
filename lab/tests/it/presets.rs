//! The lab's presets, pinned: a short in-process training of `--preset climb` and `--preset
//! teacher` at seed 3 and their evaluation against the baselines on 3 episodes give the digests
//! of the tree before the lab moved out of the core (its `eval.json`, compared field for
//! field). And each preset turns on what its teacher reads.

use uavnes_lab::LabConfig;
use uavnes_testkit::pinned_run_digest;

fn preset_digest(preset: &str) -> (u64, f64) {
    let c = uavnes_lab::config_builder()
        .preset(preset)
        .and_then(|b| b.build())
        .unwrap();
    pinned_run_digest(&c, &uavnes_lab::EXTENSIONS, preset)
}

#[test]
fn the_climb_preset_evaluates_as_before() {
    let (d, coverage) = preset_digest("climb");
    assert_eq!(
        d,
        709873078064617037,
        "climb drifted: {:.4} % coverage",
        100.0 * coverage
    );
}

#[test]
fn the_teacher_preset_evaluates_as_before() {
    let (d, coverage) = preset_digest("teacher");
    assert_eq!(
        d,
        7570391291459917881,
        "teacher drifted: {:.4} % coverage",
        100.0 * coverage
    );
}

#[test]
fn the_presets_turn_on_what_their_teachers_read() {
    for (preset, climb) in [("teacher", false), ("climb", true)] {
        let c = uavnes_lab::config_builder()
            .preset(preset)
            .and_then(|b| b.build())
            .unwrap();
        let lab = LabConfig::of(&c);
        assert!(lab.claim && lab.offset_scale_m == 50.0 && lab.teacher_weight == 5.0);
        assert_eq!(lab.climb, climb, "{preset}");
        // Without the claim its teacher reads, the preset is refused.
        let e = uavnes_lab::config_builder()
            .preset(preset)
            .unwrap()
            .set("lab.claim=false")
            .build()
            .unwrap_err();
        let field = if climb {
            "lab.climb"
        } else {
            "lab.teacher_weight"
        };
        assert!(e.to_string().contains(field), "{preset}: {e}");
    }
}
