//! Test helpers shared by more than one crate's tests.
//!
//! - [`ThreadCounting`]: a global allocator that counts the allocations of each thread, for
//!   the tests that check a hot path allocates nothing (`hal/tests/no_alloc.rs`,
//!   `estimator/tests/no_alloc.rs`). A test binary installs it with
//!   `#[global_allocator] static GLOBAL: ThreadCounting = ThreadCounting;` and reads
//!   [`allocations`] before and after the code it checks. Per thread, because the tests of one
//!   file run on parallel threads and would otherwise count each other.
//!
//! The end-to-end tests that start the real binaries live with the binary (`cbrc/tests/`),
//! where Cargo gives them the binaries' paths.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting each thread's allocations and reallocations.
pub struct ThreadCounting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Allocations and reallocations made so far by the calling thread (with [`ThreadCounting`]
/// installed as the global allocator; 0 otherwise).
pub fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    // `try_with`: a thread's last deallocations may run after its locals are gone.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is passed on unchanged to `System`; the count is a thread-local `Cell`
// whose access does not allocate.
unsafe impl GlobalAlloc for ThreadCounting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        System.realloc(ptr, layout, new_size)
    }
}

/// Panics unless [`ThreadCounting`] is the global allocator and counts this thread: a check
/// that passes because nothing is counted would prove nothing.
pub fn assert_counting() {
    let before = allocations();
    drop(std::hint::black_box(Box::new(0u64)));
    assert!(allocations() > before, "ThreadCounting is not the global allocator of this test binary");
}
