//! Scene sources: what the simulated cameras see.
//!
//! [`PlainScene`] is a cheap seeded test pattern; the mesh renderer implements the same trait.

use grab_core::joints::JOINT_COUNT;
use grab_core::time::Instant;

use crate::rng::Rng;

/// What a scene source needs to draw one stereo pair.
#[derive(Clone, Copy, Debug)]
pub struct FrameRequest<'a> {
    /// Capture time of the left image.
    pub time: Instant,
    /// Frame number since the start (0, 1, 2, ...).
    pub index: u64,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// The body's joint positions at capture time (head yaw/pitch place the cameras).
    pub joints: &'a [f32; JOINT_COUNT],
}

/// Draws stereo pairs into caller-provided buffers of `width·height` bytes each.
pub trait SceneSource {
    /// Render the left and right luminance planes (stride = width).
    fn render(&mut self, request: &FrameRequest<'_>, left: &mut [u8], right: &mut [u8]);
}

/// A seeded test pattern: a smooth gradient with a few boxes and a dark disc, the right view
/// shifted by a fixed disparity, plus per-frame noise. Same seed and frame, same bytes.
///
/// ```
/// use grab_hal_mock::scene::{FrameRequest, PlainScene, SceneSource};
/// use grab_core::time::Instant;
/// let mut s = PlainScene::new(5);
/// let (mut l, mut r) = (vec![0u8; 64 * 48], vec![0u8; 64 * 48]);
/// let joints = [0.0; 25];
/// let req = FrameRequest { time: Instant::ZERO, index: 0, width: 64, height: 48, joints: &joints };
/// s.render(&req, &mut l, &mut r);
/// let (mut l2, mut r2) = (vec![0u8; 64 * 48], vec![0u8; 64 * 48]);
/// PlainScene::new(5).render(&req, &mut l2, &mut r2);
/// assert_eq!((l, r), (l2, r2));
/// ```
#[derive(Clone, Debug)]
pub struct PlainScene {
    seed: u64,
    boxes: [(f32, f32, f32, f32, u8); 4],
    disparity: f32,
    noise: f32,
}

impl PlainScene {
    /// A pattern from a seed.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut boxes = [(0.0, 0.0, 0.0, 0.0, 0u8); 4];
        for b in boxes.iter_mut() {
            let x0 = rng.uniform(0.0, 0.8) as f32;
            let y0 = rng.uniform(0.0, 0.8) as f32;
            *b = (
                x0,
                y0,
                x0 + rng.uniform(0.05, 0.2) as f32,
                y0 + rng.uniform(0.05, 0.2) as f32,
                rng.uniform(40.0, 220.0) as u8,
            );
        }
        PlainScene {
            seed,
            boxes,
            disparity: 0.04,
            noise: 2.0,
        }
    }

    fn shade(&self, u: f32, v: f32) -> f32 {
        let mut g = 90.0 + 60.0 * u + 30.0 * v;
        for &(x0, y0, x1, y1, c) in &self.boxes {
            if u >= x0 && u < x1 && v >= y0 && v < y1 {
                g = c as f32;
            }
        }
        let (du, dv) = (u - 0.5, v - 0.55);
        if du * du + dv * dv < 0.01 {
            g = 30.0;
        }
        g
    }
}

impl SceneSource for PlainScene {
    fn render(&mut self, request: &FrameRequest<'_>, left: &mut [u8], right: &mut [u8]) {
        let (w, h) = (request.width, request.height);
        let mut rng = Rng::new(self.seed).fork(request.index);
        for y in 0..h {
            let v = y as f32 / h as f32;
            for x in 0..w {
                let u = x as f32 / w as f32;
                let nl = rng.normal() as f32 * self.noise;
                let nr = rng.normal() as f32 * self.noise;
                left[y * w + x] = (self.shade(u, v) + nl).clamp(0.0, 255.0) as u8;
                right[y * w + x] = (self.shade(u + self.disparity, v) + nr).clamp(0.0, 255.0) as u8;
            }
        }
    }
}
