//! Our mug, made in code: 95 mm tall, 75 mm across, 4 mm wall, with a handle.
//!
//! Model frame: z up, origin at the centre of the bottom, metres; the handle points along +x.
//! Faces are counter-clockwise seen from outside and carry four labels: `body` (outer wall and
//! bottom), `rim`, `inside` (inner wall and inner bottom) and `handle`. The rim's own label makes
//! its front edge a contour edge (an edge between visible faces of different labels, paper III.A).
//!
//! The walls are split into bands about 12 mm high because the rasterizer uses one point per
//! contour edge (its midpoint): long edges would give sparse contours.
//!
//! ```
//! let mug = grab_hal_mock::mug::mug();
//! let (lo, hi) = mug.bounds();
//! assert!((hi.z - lo.z - 0.095).abs() < 1e-6);
//! assert!((hi.y - lo.y - 0.075).abs() < 1e-3);
//! assert!(hi.x > 0.06); // the handle
//! ```

use glam::Vec3;

use crate::render::Mesh;

/// Height, m.
pub const HEIGHT: f32 = 0.095;
/// Outer radius, m.
pub const RADIUS: f32 = 0.0375;
/// Wall thickness, m.
pub const WALL: f32 = 0.004;
/// Bottom thickness, m.
pub const BOTTOM: f32 = 0.006;
/// Segments around the axis.
pub const SEGMENTS: usize = 32;

struct Builder {
    mesh: Mesh,
    segments: usize,
}

impl Builder {
    fn v(&mut self, p: Vec3) -> u32 {
        self.mesh.vertices.push(p);
        (self.mesh.vertices.len() - 1) as u32
    }

    fn tri(&mut self, a: u32, b: u32, c: u32, label: u16) {
        self.mesh.faces.push([a, b, c]);
        self.mesh.labels.push(label);
    }

    /// Quad `a b c d`, counter-clockwise seen from the front.
    fn quad(&mut self, a: u32, b: u32, c: u32, d: u32, label: u16) {
        self.tri(a, b, c, label);
        self.tri(a, c, d, label);
    }

    /// A ring of `SEGMENTS` vertices at height `z` and radius `r`; returns the first index.
    fn ring(&mut self, z: f32, r: f32) -> u32 {
        let first = self.mesh.vertices.len() as u32;
        for j in 0..self.segments {
            let a = j as f32 / self.segments as f32 * core::f32::consts::TAU;
            self.v(Vec3::new(r * a.cos(), r * a.sin(), z));
        }
        first
    }

    /// Join ring `lo` to ring `hi`; `outward` faces away from the axis.
    fn band(&mut self, lo: u32, hi: u32, outward: bool, label: u16) {
        let n = self.segments as u32;
        for j in 0..n {
            let k = (j + 1) % n;
            if outward {
                self.quad(lo + j, lo + k, hi + k, hi + j, label);
            } else {
                self.quad(lo + j, hi + j, hi + k, lo + k, label);
            }
        }
    }

    /// Close a ring with a fan to a centre vertex; `up` faces +z.
    fn disc(&mut self, ring: u32, z: f32, up: bool, label: u16) {
        let c = self.v(Vec3::new(0.0, 0.0, z));
        let n = self.segments as u32;
        for j in 0..n {
            let k = (j + 1) % n;
            if up {
                self.tri(c, ring + j, ring + k, label);
            } else {
                self.tri(c, ring + k, ring + j, label);
            }
        }
    }
}

/// The proportions of a mug made by [`mug_shaped`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MugShape {
    /// Height, m.
    pub height: f32,
    /// Outer radius at the bottom, m.
    pub radius: f32,
    /// Outer radius at the rim over that at the bottom (1: a cylinder; > 1: flaring).
    pub flare: f32,
    /// Wall thickness, m.
    pub wall: f32,
    /// Bottom thickness, m.
    pub bottom: f32,
    /// Segments around the axis (few: a faceted mug).
    pub segments: usize,
    /// How far the handle's "C" reaches out of the wall, m.
    pub handle_reach: f32,
    /// Half the height of the handle's "C", m.
    pub handle_half_height: f32,
    /// Height of the handle's centre, m.
    pub handle_centre: f32,
    /// Half widths of the handle's section: across (y) and along the C, m.
    pub handle_section: (f32, f32),
}

impl MugShape {
    /// Our mug ([`mug`]).
    pub const OURS: MugShape = MugShape {
        height: HEIGHT,
        radius: RADIUS,
        flare: 1.0,
        wall: WALL,
        bottom: BOTTOM,
        segments: SEGMENTS,
        handle_reach: 0.026,
        handle_half_height: 0.030,
        handle_centre: 0.050,
        handle_section: (0.005, 0.0035),
    };

    /// Other mugs for data that does not look like ours: `[tall and slim with a thin handle,
    /// squat and wide, a faceted 12-sided flaring cup with a thin small handle, a 16-sided
    /// espresso cup]`.
    pub const OTHERS: [MugShape; 4] = [
        MugShape {
            height: 0.115,
            radius: 0.030,
            flare: 1.0,
            wall: 0.003,
            bottom: 0.006,
            segments: 40,
            handle_reach: 0.022,
            handle_half_height: 0.038,
            handle_centre: 0.062,
            handle_section: (0.0025, 0.002),
        },
        MugShape {
            height: 0.075,
            radius: 0.045,
            flare: 1.0,
            wall: 0.005,
            bottom: 0.006,
            segments: 36,
            handle_reach: 0.028,
            handle_half_height: 0.022,
            handle_centre: 0.040,
            handle_section: (0.006, 0.004),
        },
        MugShape {
            height: 0.090,
            radius: 0.032,
            flare: 1.25,
            wall: 0.004,
            bottom: 0.006,
            segments: 12,
            handle_reach: 0.020,
            handle_half_height: 0.024,
            handle_centre: 0.048,
            handle_section: (0.0025, 0.002),
        },
        MugShape {
            height: 0.060,
            radius: 0.030,
            flare: 1.1,
            wall: 0.004,
            bottom: 0.005,
            segments: 16,
            handle_reach: 0.018,
            handle_half_height: 0.017,
            handle_centre: 0.032,
            handle_section: (0.004, 0.003),
        },
    ];
}

/// The mug mesh.
pub fn mug() -> Mesh {
    mug_shaped(&MugShape::OURS)
}

/// A mug of `shape`, labelled as [`mug`] is (`body`, `rim`, `inside`, `handle`).
pub fn mug_shaped(shape: &MugShape) -> Mesh {
    const BODY: u16 = 0;
    const RIM: u16 = 1;
    const INSIDE: u16 = 2;
    const HANDLE: u16 = 3;
    let mut b = Builder {
        mesh: Mesh {
            label_names: ["body", "rim", "inside", "handle"]
                .map(String::from)
                .to_vec(),
            ..Mesh::default()
        },
        segments: shape.segments.max(3),
    };
    let (height, bottom) = (shape.height, shape.bottom);
    // Outer radius at height fraction t (our mug: `RADIUS` everywhere, the same floats).
    let outer = |t: f32| {
        if shape.flare == 1.0 {
            shape.radius
        } else {
            shape.radius * (1.0 + (shape.flare - 1.0) * t)
        }
    };
    // Outer wall: 8 bands.
    let bands = 8;
    let mut rings = Vec::new();
    for k in 0..=bands {
        let t = k as f32 / bands as f32;
        rings.push(b.ring(height * k as f32 / bands as f32, outer(t)));
    }
    for k in 0..bands {
        b.band(rings[k], rings[k + 1], true, BODY);
    }
    b.disc(rings[0], 0.0, false, BODY);
    // Inner wall: 7 bands from the rim down to the inner bottom.
    let ibands = 7;
    let mut irings = Vec::new();
    for k in 0..=ibands {
        let z = bottom + (height - bottom) * k as f32 / ibands as f32;
        irings.push(b.ring(z, outer(z / height) - shape.wall));
    }
    for k in 0..ibands {
        b.band(irings[k], irings[k + 1], false, INSIDE);
    }
    b.disc(irings[0], bottom, true, INSIDE);
    // Rim: outer top ring to inner top ring, facing up.
    b.band(irings[ibands], rings[bands], false, RIM);
    // The wall radius at the C's lower end: on a flaring mug the wall is narrowest there, and
    // both ends must run into it.
    let at = (shape.handle_centre - shape.handle_half_height) / height;
    handle(&mut b, shape, outer(at), HANDLE);
    b.mesh
}

/// A closed tube along a "C" in the xz-plane whose ends run horizontally into the wall, so its
/// end caps lie inside the wall and never show.
fn handle(b: &mut Builder, shape: &MugShape, wall_radius: f32, label: u16) {
    let (x0, a, zc, hb) = (
        wall_radius - 0.0015,
        shape.handle_reach,
        shape.handle_centre,
        shape.handle_half_height,
    );
    let (steps, around) = (16usize, 10usize);
    let (wy, wn) = shape.handle_section;
    let mut first = Vec::new();
    let mut centres = Vec::new();
    for s in 0..=steps {
        let th = core::f32::consts::FRAC_PI_2 - core::f32::consts::PI * s as f32 / steps as f32;
        let p = Vec3::new(x0 + a * th.cos(), 0.0, zc + hb * th.sin());
        let t = Vec3::new(-a * th.sin(), 0.0, hb * th.cos()).normalize();
        let n = t.cross(Vec3::Y);
        first.push(b.mesh.vertices.len() as u32);
        centres.push(p);
        for j in 0..around {
            let q = j as f32 / around as f32 * core::f32::consts::TAU;
            b.v(p + n * (wn * q.cos()) + Vec3::Y * (wy * q.sin()));
        }
    }
    let m = around as u32;
    for s in 0..steps {
        let (r0, r1) = (first[s], first[s + 1]);
        for j in 0..m {
            let k = (j + 1) % m;
            // Outward normals (checked by the signed-volume test below).
            b.quad(r0 + j, r0 + k, r1 + k, r1 + j, label);
        }
    }
    // End caps.
    for (end, ring) in [(0usize, first[0]), (steps, first[steps])] {
        let c = b.v(centres[end]);
        for j in 0..m {
            let k = (j + 1) % m;
            if end == 0 {
                b.tri(c, ring + j, ring + k, label);
            } else {
                b.tri(c, ring + k, ring + j, label);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume of the faces with `label` (positive for outward orientation).
    fn volume(m: &Mesh, keep: impl Fn(u16) -> bool) -> f32 {
        m.faces
            .iter()
            .zip(&m.labels)
            .filter(|(_, &l)| keep(l))
            .map(|(f, _)| {
                let [a, b, c] = f.map(|i| m.vertices[i as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn faces_point_outward_and_volumes_are_right() {
        let m = mug();
        let pi = core::f32::consts::PI;
        // Body (all but the handle) is closed: outer cylinder minus the inner cavity.
        let body = volume(&m, |l| l != 3);
        let ring_area = |r: f32| {
            0.5 * SEGMENTS as f32 * r * r * (core::f32::consts::TAU / SEGMENTS as f32).sin()
        };
        let expected = ring_area(RADIUS) * HEIGHT - ring_area(RADIUS - WALL) * (HEIGHT - BOTTOM);
        assert!(
            (body - expected).abs() < 1e-3 * expected,
            "{body} vs {expected}"
        );
        assert!(expected > 0.3 * pi * RADIUS * RADIUS * HEIGHT * 0.2);
        // The handle is a closed tube: positive volume.
        assert!(volume(&m, |l| l == 3) > 1e-6);
        assert_eq!(m.faces.len(), m.labels.len());
    }

    #[test]
    fn other_mugs_are_closed_and_have_their_proportions() {
        for shape in MugShape::OTHERS {
            let m = mug_shaped(&shape);
            let (lo, hi) = m.bounds();
            assert!((hi.z - lo.z - shape.height).abs() < 1e-5, "{shape:?}");
            // The widest the body gets (at the rim when it flares) and the handle beyond it.
            let rim = shape.radius * shape.flare.max(1.0);
            assert!((hi.y - lo.y - 2.0 * rim).abs() < 0.1 * rim, "{shape:?}");
            assert!(hi.x > shape.radius + shape.handle_reach * 0.8, "{shape:?}");
            // Body and handle closed and outward (positive volumes), labels as our mug's.
            assert!(volume(&m, |l| l != 3) > 0.0 && volume(&m, |l| l == 3) > 1e-7);
            assert_eq!(m.label_names, mug().label_names);
            assert_eq!(m.faces.len(), m.labels.len());
        }
        assert_eq!(mug_shaped(&MugShape::OURS), mug());
    }
}
