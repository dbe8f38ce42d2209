//! `Env::step` and the observations allocate nothing. The counting allocator of this test binary
//! counts per thread, so tests running beside this one do not disturb the count.

use uavnes_envsim::{Action, Env};
use uavnes_testkit::alloc_count::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_and_observe_do_not_allocate() {
    let c = uavnes_shared::Config::default_scenario();
    let mut env = Env::new(&c);
    let mut obs = vec![0f32; env.dims.obs * env.dims.n_uavs];
    let mut state = vec![0f32; env.dims.state];
    let actions = [Action {
        v_mps: [20.0, -3.0],
        power_w: 0.9,
    }; 3];
    // Warm up over several episodes so every buffer has met its largest size.
    for seed in 0..30 {
        env.reset(seed);
        while !env.step(&actions).done {}
    }
    env.reset(99);
    let before = allocations();
    for _ in 0..100 {
        env.step(&actions);
        env.observations(&mut obs);
        env.global_state(&mut state);
    }
    assert_eq!(allocations() - before, 0, "allocations inside step/observe");
}
