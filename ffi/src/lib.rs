//! # grab-ffi
//!
//! A C ABI over [`grab_core`], for robot software written in C or C++ that links
//! `libgrab_ffi.a` (or `libgrab_ffi.so`) into its own process: the closed-loop grasp controller,
//! the detector alone and the planner alone. The header is `ffi/include/grab.h` (generated from
//! this crate by cbindgen); how to build and link is in `ffi/README.md`.
//!
//! The rules every function keeps:
//!
//! * **No allocation.** Every object lives in storage the caller provides (`*_storage_size`,
//!   `*_storage_align`, `*_init`); blobs (the model, the maps) are borrowed, not copied. There is
//!   nothing to free: the caller owns the storage and may free or reuse it when done.
//! * **No unwinding across the boundary**, and no panics on any input (see the README's
//!   "Panics" for how a bug would end).
//! * **Every pointer and length is checked**: NULL, a short buffer or storage, an out-of-range
//!   enumeration value, a non-finite number where a finite one is needed — each is a
//!   [`GrabStatus`] error code, and nothing is written on an error.
//! * **No clock, no threads, no global state**: time is an argument; a handle may be used from
//!   any thread, by one thread at a time.
#![no_std]
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(missing_docs, clippy::undocumented_unsafe_blocks)]
// The extern functions check their pointers (NULL is an error code), so they are `unsafe` only
// for what cannot be checked (that a non-NULL pointer is valid): documented per function.

// The panic runtime: libstd's (a panic in an `extern "C"` function aborts the process, it never
// unwinds into C), unless the `panic-handler` feature provides a `no_std` one that aborts too.
#[cfg(any(test, not(feature = "panic-handler")))]
extern crate std;

#[cfg(all(feature = "panic-handler", not(test)))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    extern "C" {
        fn abort() -> !;
    }
    // SAFETY: the C library's abort() takes nothing and never returns.
    unsafe { abort() }
}

/// The precompiled `core` (built for unwinding) names the unwinder's personality routine in its
/// unwind tables. Built with `panic = "abort"` and the handler above, nothing in this library
/// ever unwinds, so the routine is never called; this definition only satisfies the linker (the
/// stable-Rust stand-in for rebuilding `core` with `-Zbuild-std`).
#[cfg(all(feature = "panic-handler", not(test)))]
#[no_mangle]
extern "C" fn rust_eh_personality() {}

pub mod controller;
pub mod detector;
pub mod planner;
pub mod status;
pub mod types;
mod util;

pub use controller::*;
pub use detector::*;
pub use planner::*;
pub use status::*;
pub use types::*;

/// The version of this ABI: bumped whenever a struct or a function changes incompatibly.
pub const GRAB_ABI_VERSION: u32 = 2;

/// Stack a thread that calls into the library should have, bytes: init of a controller or a
/// planner builds a planning session (600 KB) on the stack and needs up to 2 MB in a debug
/// build; every detector call builds a contour scorer (130 KB) there. The zero-allocation tests
/// run the controller, the detector and the planner on a thread of exactly this size.
pub const GRAB_STACK_BYTES: usize = 4 << 20;

/// The ABI version the library was built with (`GRAB_ABI_VERSION` of its header): compare with
/// the header's to catch a stale library.
#[no_mangle]
pub extern "C" fn grab_abi_version() -> u32 {
    GRAB_ABI_VERSION
}

#[cfg(test)]
mod tests {
    /// The figures the docs give for what lives on the stack and in the storage.
    #[test]
    fn sizes_the_docs_name() {
        use core::mem::size_of;
        let session = size_of::<grab_core::plan::session::MapPlanSession>();
        let scorer = size_of::<grab_core::grasp_controller::Scorer<'static>>();
        std::eprintln!("planning session {session} bytes, contour scorer {scorer} bytes");
        assert!((500_000..700_000).contains(&session), "{session}");
        assert!((100_000..160_000).contains(&scorer), "{scorer}");
        assert!(2 * session + scorer < super::GRAB_STACK_BYTES / 2);
    }
}
