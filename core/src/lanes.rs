//! Lane-wise operations on glam's [`Vec4`] that glam does not offer, with one result on every
//! target: `sqrtps` where SSE is enabled, the scalar IEEE operation elsewhere. Both are correctly
//! rounded, so a SIMD build and the scalar (i586) build give the same bits.
#![allow(unsafe_code)]

use glam::Vec4;

/// The square root of each lane (IEEE 754, correctly rounded; one `sqrtps` instead of four
/// `sqrtss` on x86).
///
/// ```
/// use glam::Vec4;
/// use grab_core::lanes::sqrt;
/// let r = sqrt(Vec4::new(4.0, 9.0, 2.0, 0.0));
/// assert_eq!(r, Vec4::new(2.0, 3.0, 2f32.sqrt(), 0.0));
/// ```
#[inline(always)]
pub fn sqrt(v: Vec4) -> Vec4 {
    #[cfg(all(
        any(target_arch = "x86", target_arch = "x86_64"),
        target_feature = "sse"
    ))]
    {
        #[cfg(target_arch = "x86")]
        use core::arch::x86::{_mm_loadu_ps, _mm_sqrt_ps, _mm_storeu_ps};
        #[cfg(target_arch = "x86_64")]
        use core::arch::x86_64::{_mm_loadu_ps, _mm_sqrt_ps, _mm_storeu_ps};
        let a = v.to_array();
        let mut r = [0f32; 4];
        // SAFETY: SSE is enabled at compile time (the `cfg` above); the load reads and the store
        // writes the 16 bytes of the two local arrays.
        unsafe { _mm_storeu_ps(r.as_mut_ptr(), _mm_sqrt_ps(_mm_loadu_ps(a.as_ptr()))) };
        Vec4::from_array(r)
    }
    #[cfg(not(all(
        any(target_arch = "x86", target_arch = "x86_64"),
        target_feature = "sse"
    )))]
    {
        Vec4::from_array(v.to_array().map(libm::sqrtf))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_sqrt_is_the_scalar_ieee_sqrt() {
        let mut x = 1.0e-40f32; // from subnormals up to the overflow range
        while x < 3.0e38 {
            let v = Vec4::new(x, 2.0 * x, x * 1.37, x + 1.0);
            let got = sqrt(v).to_array();
            for (g, w) in got.iter().zip(v.to_array()) {
                assert_eq!(g.to_bits(), libm::sqrtf(w).to_bits(), "{w}");
            }
            x *= 3.1;
        }
        let s = sqrt(Vec4::new(0.0, -0.0, f32::INFINITY, -1.0)).to_array();
        assert_eq!(s[..3], [0.0, -0.0, f32::INFINITY]);
        assert!(s[3].is_nan());
    }
}
