//! The step loop of an expression plant and leader allocates nothing (issue 13: parse once,
//! evaluate without allocating). A counting global allocator of this test binary only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as is.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn an_expression_plant_and_leader_step_without_allocating() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/paper_expr.toml");
    let sc = agents::scenario::Scenario::load(Some(&path), &[]).unwrap();
    let mut x: Vec<f64> = sc.x0.concat();
    let u = [0.1, -0.2, 0.3, -0.4];
    let mut x0 = [0.0; 2];
    let before = ALLOCS.load(Ordering::Relaxed);
    for k in 0..1000 {
        let t = k as f64 * 1e-3;
        sc.plant.rk4_step_all(t, 1e-3, &mut x, &u);
        sc.leader.state(t, &mut x0);
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert!(x.iter().chain(&x0).all(|v| v.is_finite()));
    assert_eq!(after - before, 0, "allocations in 1000 plant and leader steps");
}
