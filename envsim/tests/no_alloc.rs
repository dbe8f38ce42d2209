//! `Env::step` allocates nothing (a counting global allocator in this test binary).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use uavnes_envsim::{Action, Env};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_and_observe_do_not_allocate() {
    // With the claim and the climb of o_i and the shaping potential too, whatever the default.
    let c = uavnes_shared::config::ConfigBuilder::new()
        .set("observation.claim=true")
        .set("observation.climb=true")
        .set("reward.shaping=1")
        .build()
        .unwrap();
    assert!(c.observation.claim && c.observation.climb && c.reward.shaping == 1.0);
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
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..100 {
        env.step(&actions);
        env.observations(&mut obs);
        env.global_state(&mut state);
    }
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst) - before,
        0,
        "allocations inside step/observe"
    );
}
