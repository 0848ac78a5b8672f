//! The closed loop recording every row to a CSV file allocates nothing per step: the recorder's
//! chunks are allocated before the run and recycled between the loop and the writer thread. Counted
//! with a counting global allocator (its own test binary, one test: nothing else allocates in the
//! process meanwhile), the allocations of a run do not grow with its length.
mod hil_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use harness::record::RecordSpec;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a side effect.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract for `alloc` is the system allocator's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` / `System.realloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for `dealloc`, and `new_size` is the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const TS: f64 = 1e-4;

/// Allocations of one closed-loop run of `n` steps, every row streamed to `csv`.
fn allocations(n: u64, csv: &std::path::Path) -> u64 {
    let mut spec = hil_support::loop_spec(TS, n, Default::default());
    spec.record = RecordSpec::to_csv(hil_support::loop_columns(), csv);
    let system = hil_support::loop_system(hil_support::fosmc(TS), hil_support::nominal_plant(), hil_support::sine());
    let before = ALLOCS.load(Ordering::Relaxed);
    let report = harness::cosim::run(system, &spec).unwrap();
    let count = ALLOCS.load(Ordering::Relaxed) - before;
    assert!(report.end.is_completed(), "{}", report.end.describe());
    assert_eq!(report.record.rows, n + 1);
    count
}

#[test]
fn a_recorded_closed_loop_does_not_allocate_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trace.csv");
    allocations(1000, &csv); // first use of the thread-locals, the channels' wakers
    let short = allocations(10_000, &csv);
    let long = allocations(1_000_000, &csv);
    let rows = harness::record::read_table(&csv).unwrap().rows();
    assert_eq!(rows, 1_000_001, "every row is in the file");
    // 990,000 more steps and about 480 more chunk hand-offs between the loop and the writer: one
    // allocation per step would be 990,000 more, one per hand-off 480 more. What a run allocates
    // besides is per run (the file, the writer thread, the pool), the same for both lengths; a
    // blocked channel wait uses its thread's cached context, made in the warm-up run. So the long
    // run may exceed the short one only by a few allocations of that kind (16: measured 2), well
    // below one per hand-off.
    let handoffs = 1_000_000 / 2048;
    println!("allocations: {short} for 10 k steps, {long} for 1 M steps ({handoffs} chunk hand-offs)");
    assert!(long <= short + 16, "1 M steps made {long} allocations, 10 k steps {short}: the loop allocates as it runs");
}
