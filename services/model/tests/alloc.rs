//! The forward calls allocate nothing: every buffer lives in `Workspace`, allocated once.
//!
//! A counting global allocator counts the allocations of this thread while the flag is set
//! (other threads of the test harness are not counted).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Workspace};

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    f();
    ON.with(|o| o.set(false));
    COUNT.with(|c| c.get())
}

#[test]
fn forward_passes_allocate_nothing() {
    for (model, scenes) in [
        (random_model(), fixture_scenes()),
        (random_model_v2(), fixture_scenes_v2()),
        (random_model_v3(), fixture_scenes_v3()),
    ] {
        let mut ws = Workspace::new(&model);
        let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
        let mut out = Decoded::boxed();
        let rollout = straight(10.0);
        // The very first calls, right after Workspace::new, on every kind of scene.
        for input in &scenes {
            let n = counted(|| {
                model.backbone(input, &mut ws, &mut feats);
                model.decode_mpp(input, &feats, &mut ws, &mut out);
                model.decode_cmp(input, &feats, &rollout, &mut ws, &mut out);
                model.decode_cmp_chunks(input, &feats, &rollout, 6, &mut ws, &mut out);
            });
            assert_eq!(
                n, 0,
                "{n} allocations in the forward passes (v{}, {} agents)",
                model.config.version, input.num_agents
            );
        }
    }
    // The counter works.
    assert!(counted(|| drop(std::hint::black_box(vec![1u8; 10]))) >= 1);
}
