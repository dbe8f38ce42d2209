//! With the claim and the climb in o_i and the shaping term, a step and the observations still
//! allocate nothing. The counting allocator of this test binary counts per thread, so tests
//! running beside this one do not disturb the count.

use uavnes_envsim::Action;
use uavnes_testkit::alloc_count::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_and_observe_with_the_lab_parts_do_not_allocate() {
    let c = uavnes_lab::config_builder()
        .set("lab.claim=true")
        .set("lab.climb=true")
        .set("lab.shaping=1")
        .build()
        .unwrap();
    let mut env = uavnes_lab::env(&c);
    assert!(env.reward_term().is_some());
    let mut obs = vec![0f32; env.dims.obs * env.dims.n_uavs];
    let actions = [Action {
        v_mps: [20.0, -3.0],
        power_w: 0.9,
    }; 3];
    for seed in 0..30 {
        env.reset(seed);
        while !env.step(&actions).done {}
    }
    env.reset(99);
    let before = allocations();
    for _ in 0..100 {
        env.step(&actions);
        env.observations(&mut obs);
    }
    assert_eq!(allocations() - before, 0, "allocations inside step/observe");
}
