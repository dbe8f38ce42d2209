//! With the claim and the climb in o_i and the shaping term, a step and the observations still
//! allocate nothing. The counting allocator of this test binary counts per thread, so tests
//! running beside this one do not disturb the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use uavnes_envsim::Action;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCS.try_with(|a| a.set(a.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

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
    let before = ALLOCS.with(Cell::get);
    for _ in 0..100 {
        env.step(&actions);
        env.observations(&mut obs);
    }
    assert_eq!(
        ALLOCS.with(Cell::get) - before,
        0,
        "allocations inside step/observe"
    );
}
