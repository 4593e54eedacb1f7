//! Checked access to what the caller hands in: pointers, lengths, storage and handles.
//!
//! Every function of the ABI goes through these before it touches a pointer: a NULL pointer is
//! [`GRAB_E_NULL`], a length beyond `isize::MAX` is [`GRAB_E_BAD_ARGUMENT`], storage that is
//! misaligned or short is refused before anything is written, and a handle must carry the magic
//! number its `*_init` wrote. Structs are read and written unaligned, so the caller's structs need
//! no particular alignment; only the storage does.

use core::ffi::c_void;

use crate::status::*;

/// Read a struct the caller filled in.
///
/// # Safety
/// `p` must be NULL or point to a readable `T` (any alignment). `T` must be valid for every bit
/// pattern (the ABI's input structs are: numbers and pointers only).
pub(crate) unsafe fn read_in<T: Copy>(p: *const T) -> Result<T, GrabStatus> {
    if p.is_null() {
        return Err(GRAB_E_NULL);
    }
    // SAFETY: non-null and readable by the caller's contract; unaligned reads need no alignment.
    Ok(unsafe { p.read_unaligned() })
}

/// An output pointer, checked before any work is done (so that nothing is half-written).
pub(crate) fn out<T>(p: *mut T) -> Result<Out<T>, GrabStatus> {
    if p.is_null() {
        Err(GRAB_E_NULL)
    } else {
        Ok(Out(p))
    }
}

/// An optional output pointer (NULL: not wanted).
pub(crate) fn out_opt<T>(p: *mut T) -> Option<Out<T>> {
    (!p.is_null()).then_some(Out(p))
}

/// A non-null output pointer.
pub(crate) struct Out<T>(*mut T);

impl<T> Out<T> {
    /// Write the result.
    ///
    /// # Safety
    /// The pointer must be writable for a `T` (any alignment) and not overlap anything the
    /// library reads in the same call.
    pub(crate) unsafe fn write(self, v: T) {
        // SAFETY: non-null (checked at construction), writable by the caller's contract.
        unsafe { self.0.write_unaligned(v) }
    }
}

/// The caller's bytes.
///
/// # Safety
/// `p` must be NULL or point to `len` readable bytes that are not written while the returned
/// slice lives (`'a`, which the caller of this function chooses and must honour).
pub(crate) unsafe fn bytes<'a>(p: *const u8, len: usize) -> Result<&'a [u8], GrabStatus> {
    if p.is_null() {
        return Err(GRAB_E_NULL);
    }
    if len > isize::MAX as usize {
        return Err(GRAB_E_BAD_ARGUMENT);
    }
    // SAFETY: non-null, at most isize::MAX bytes, readable and unchanged for 'a by the contract.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// Convert `n` structs of the caller's array into `buf` (`n` at most `N`): NULL with `n == 0` is
/// the empty array.
///
/// # Safety
/// `p` must be NULL or point to `n` readable `T` (any alignment), valid for every bit pattern.
pub(crate) unsafe fn read_array<T: Copy, U: Copy, const N: usize>(
    p: *const T,
    n: usize,
    fill: U,
    convert: impl Fn(T) -> Result<U, GrabStatus>,
) -> Result<([U; N], usize), GrabStatus> {
    let mut buf = [fill; N];
    if n == 0 {
        return Ok((buf, 0));
    }
    if p.is_null() {
        return Err(GRAB_E_NULL);
    }
    if n > N {
        return Err(GRAB_E_TOO_MANY);
    }
    for (i, slot) in buf.iter_mut().take(n).enumerate() {
        // SAFETY: i < n, so `p.add(i)` stays inside the caller's array of n elements.
        *slot = convert(unsafe { p.add(i).read_unaligned() })?;
    }
    Ok((buf, n))
}

/// `x` rounded up to a multiple of `align` (a power of two), `None` on overflow.
pub(crate) const fn round_up(x: usize, align: usize) -> Option<usize> {
    match x.checked_add(align - 1) {
        Some(v) => Some(v & !(align - 1)),
        None => None,
    }
}

/// Check caller storage for an object that needs `needed` bytes aligned to `align`.
pub(crate) fn check_storage(
    storage: *mut c_void,
    len: usize,
    needed: usize,
    align: usize,
) -> Result<*mut u8, GrabStatus> {
    if storage.is_null() {
        return Err(GRAB_E_NULL);
    }
    if (storage as usize) % align != 0 {
        return Err(GRAB_E_MISALIGNED);
    }
    if len < needed {
        return Err(GRAB_E_STORAGE_TOO_SMALL);
    }
    Ok(storage.cast())
}

/// Storage laid out by an `*_init`: a `#[repr(C)]` struct whose first field is `magic: u64`.
pub(crate) trait Arena {
    /// Written last by a successful init, checked by every call.
    const MAGIC: u64;
}

/// The arena behind a handle, if the handle is one of this kind.
///
/// # Safety
/// `h` must be NULL, or point to at least 8 readable bytes aligned to `align_of::<T>()` — which
/// every handle an init of this library returned does, as long as its storage lives.
pub(crate) unsafe fn arena<T: Arena, H>(h: *mut H) -> Result<*mut T, GrabStatus> {
    if h.is_null() {
        return Err(GRAB_E_NULL);
    }
    if (h as usize) % core::mem::align_of::<T>() != 0 {
        return Err(GRAB_E_BAD_HANDLE);
    }
    // SAFETY: aligned and readable (the contract); every arena starts with its `u64` magic.
    let magic = unsafe { h.cast::<u64>().read() };
    if magic != T::MAGIC {
        return Err(GRAB_E_BAD_HANDLE);
    }
    Ok(h.cast())
}

/// Convert a status-or-value result into the status, for the `extern "C"` bodies.
pub(crate) fn status(r: Result<(), GrabStatus>) -> GrabStatus {
    match r {
        Ok(()) => GRAB_OK,
        Err(e) => e,
    }
}
