//! A deterministic software renderer of grey stereo pairs: meshes in cluttered scenes.
//!
//! Per camera: triangles are clipped at a near plane, rasterized with a z-buffer (1/z
//! interpolated in screen space, pixel centres at integers) into a triangle-id buffer, then each
//! pixel is shaded from the exact ray–plane intersection with its triangle: Lambert with a
//! seeded light, an ambient term, a procedural texture (checker or value noise in the object's
//! own frame), a gain; then a `[1 2 1]` optical blur and Gaussian sensor noise. Same seed, same
//! bytes.
//!
//! [`RandomScene`] draws the scenes of `grab dataset`: the object upright (tilt ≤ 8°, any yaw) on
//! a textured table, boxes, cylinders and other meshes around it, sometimes a partial occluder,
//! and a camera 0.15–0.40 m from the object looking down 15–55°.
//!
//! ```
//! use grab_hal_mock::render::RandomScene;
//! let mug = grab_hal_mock::mug::mug();
//! let s = RandomScene::generate(3, &mug, glam::Vec3::Z, true);
//! let (w, h) = (s.rig.left.width as usize, s.rig.left.height as usize);
//! let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
//! s.render(0, &mut l, &mut r);
//! let (mut l2, mut r2) = (vec![0u8; w * h], vec![0u8; w * h]);
//! RandomScene::generate(3, &mug, glam::Vec3::Z, true).render(0, &mut l2, &mut r2);
//! assert!(l == l2 && r == r2);
//! assert!(s.model_in_left().is_some());
//! ```

use glam::{Mat3, Vec3};
use grab_core::geometry::{Intrinsics, Pose, StereoRig};

use crate::rng::Rng;
use crate::scene::{FrameRequest, SceneSource};

/// A triangle mesh with optional face labels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles (counter-clockwise seen from the front).
    pub faces: Vec<[u32; 3]>,
    /// One label index per face (empty: all 0).
    pub labels: Vec<u16>,
    /// Label names.
    pub label_names: Vec<String>,
}

impl Mesh {
    /// Axis-aligned bounds `(min, max)` (zeros for an empty mesh).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        if self.vertices.is_empty() {
            return (Vec3::ZERO, Vec3::ZERO);
        }
        self.vertices
            .iter()
            .fold((Vec3::MAX, Vec3::MIN), |(lo, hi), &p| {
                (lo.min(p), hi.max(p))
            })
    }

    /// An axis-aligned box with half sizes `h`, centred at the origin.
    pub fn cuboid(h: Vec3) -> Mesh {
        let mut m = Mesh::default();
        for k in 0..8 {
            let s = |b: usize| if k & b != 0 { 1.0 } else { -1.0 };
            m.vertices
                .push(Vec3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z));
        }
        // Outward quads.
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        for q in quads {
            m.faces.push([q[0], q[1], q[2]]);
            m.faces.push([q[0], q[2], q[3]]);
        }
        m
    }

    /// A closed surface of revolution about z through `(radius, height)` profile points
    /// (bottom to top), with `segments` around and flat caps.
    pub fn lathe(profile: &[(f32, f32)], segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let n = segments.max(3) as u32;
        for &(r, z) in profile {
            for j in 0..n {
                let a = j as f32 / n as f32 * core::f32::consts::TAU;
                m.vertices.push(Vec3::new(r * a.cos(), r * a.sin(), z));
            }
        }
        for k in 0..profile.len().saturating_sub(1) as u32 {
            for j in 0..n {
                let (a, b) = (k * n + j, k * n + (j + 1) % n);
                m.faces.push([a, b, b + n]);
                m.faces.push([a, b + n, a + n]);
            }
        }
        if let (Some(&(_, z0)), Some(&(_, z1))) = (profile.first(), profile.last()) {
            let top = (profile.len() as u32 - 1) * n;
            let c0 = m.vertices.len() as u32;
            m.vertices.push(Vec3::new(0.0, 0.0, z0));
            m.vertices.push(Vec3::new(0.0, 0.0, z1));
            for j in 0..n {
                let k = (j + 1) % n;
                m.faces.push([c0, k, j]);
                m.faces.push([c0 + 1, top + j, top + k]);
            }
        }
        m
    }

    /// A closed cylinder of radius `r` from z = 0 to z = `h`.
    pub fn cylinder(r: f32, h: f32, segments: usize) -> Mesh {
        Mesh::lathe(&[(r, 0.0), (r, h)], segments)
    }
}

/// A procedural surface texture (multiplies the albedo).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Texture {
    /// Uniform.
    Flat,
    /// A checkerboard of squares of side `scale` (m) in the object's xy-plane, the dark squares
    /// at `1 − contrast`.
    Checker {
        /// Square side, m.
        scale: f32,
        /// 0..1.
        contrast: f32,
    },
    /// Smooth value noise of feature size `scale` (m).
    Noise {
        /// Feature size, m.
        scale: f32,
        /// 0..1.
        contrast: f32,
        /// Lattice seed.
        seed: u32,
    },
    /// Parallel stripes of period `scale` (m) across the object's x axis turned by `angle` in its
    /// xy-plane (and along z on vertical faces): wood grain, blinds, book spines.
    Stripes {
        /// Period, m.
        scale: f32,
        /// 0..1.
        contrast: f32,
        /// Direction in the xy-plane, rad.
        angle: f32,
    },
    /// Nested rectangles of random grey (three levels of cells of side `scale`, `scale`/2.7 and
    /// `scale`/7.3, each overriding the coarser one at random) over fine value noise: a stand-in
    /// for photographs of posters, shelves and screens, with hard edges of every orientation
    /// and contrast.
    Collage {
        /// Largest cell side, m.
        scale: f32,
        /// 0..1.
        contrast: f32,
        /// Seed of the cells.
        seed: u32,
    },
}

/// How a surface reflects light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Diffuse reflectance 0..1.
    pub albedo: f32,
    /// Texture.
    pub texture: Texture,
}

/// A mesh placed in the world.
#[derive(Clone, Debug)]
pub struct Object {
    /// The mesh in its own frame.
    pub mesh: Mesh,
    /// Its pose.
    pub world_from_object: Pose,
    /// Its surface.
    pub material: Material,
}

/// Everything in view, and the light.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Objects.
    pub objects: Vec<Object>,
    /// Unit direction towards the light (world frame).
    pub light: Vec3,
    /// Ambient fraction 0..1.
    pub ambient: f32,
    /// Exposure gain.
    pub gain: f32,
    /// Standard deviation of the sensor noise, grey levels.
    pub noise: f32,
    /// Grey level where no object is hit.
    pub background: f32,
    /// Seed of the noise.
    pub seed: u64,
}

fn hash(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F)
        ^ seed.wrapping_mul(0x9E37_79B9);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5BD1_E995);
    h ^= h >> 15;
    (h & 0xFFFF) as f32 / 65535.0
}

fn value_noise(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let t = p - f;
    let s = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let (x, y, z) = (f.x as i32, f.y as i32, f.z as i32);
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { s.x } else { 1.0 - s.x })
                    * (if dy == 1 { s.y } else { 1.0 - s.y })
                    * (if dz == 1 { s.z } else { 1.0 - s.z });
                acc += w * hash(x + dx, y + dy, z + dz, seed);
            }
        }
    }
    acc
}

impl Texture {
    fn at(&self, p: Vec3) -> f32 {
        match *self {
            Texture::Flat => 1.0,
            Texture::Checker { scale, contrast } => {
                let q = (p / scale.max(1e-4)).floor();
                if (q.x as i64 + q.y as i64) & 1 == 0 {
                    1.0
                } else {
                    1.0 - contrast
                }
            }
            Texture::Noise {
                scale,
                contrast,
                seed,
            } => {
                let q = p / scale.max(1e-4);
                let n = 0.65 * value_noise(q, seed) + 0.35 * value_noise(q * 3.1, seed ^ 0x55);
                1.0 - contrast + contrast * n
            }
            Texture::Stripes {
                scale,
                contrast,
                angle,
            } => {
                let (sa, ca) = angle.sin_cos();
                let u = (p.x * ca + p.y * sa + p.z) / scale.max(1e-4);
                // Soft-edged stripes: a square wave through a steep sine.
                let w = (u * core::f32::consts::TAU).sin();
                1.0 - contrast * (0.5 + 0.5 * (3.0 * w).clamp(-1.0, 1.0))
            }
            Texture::Collage {
                scale,
                contrast,
                seed,
            } => {
                let mut v = 0.5;
                for (level, div) in [1.0f32, 2.7, 7.3].into_iter().enumerate() {
                    let q = (p * div / scale.max(1e-4)).floor();
                    let s = seed.wrapping_add(level as u32 * 0x0123_4567);
                    let (x, y, z) = (q.x as i32, q.y as i32, q.z as i32);
                    if level == 0 || hash(x, y, z, s ^ 0xBEEF) < 0.45 {
                        v = hash(x, y, z, s);
                    }
                }
                let fine = value_noise(p / (scale.max(1e-4) * 0.02), seed ^ 0x77);
                1.0 - contrast + contrast * (0.85 * v + 0.15 * fine)
            }
        }
    }
}

/// A stereo camera placed in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoView {
    /// Intrinsics and extrinsics.
    pub rig: StereoRig,
    /// Pose of the world in the left camera.
    pub left_from_world: Pose,
}

#[derive(Clone)]
pub(crate) struct WorldTri {
    pub(crate) p: [Vec3; 3],
    pub(crate) object: u32,
}

pub(crate) fn world_triangles(scene: &Scene) -> Vec<WorldTri> {
    let mut out = Vec::new();
    for (oi, o) in scene.objects.iter().enumerate() {
        let w: Vec<Vec3> = o
            .mesh
            .vertices
            .iter()
            .map(|&v| o.world_from_object.transform_point(v))
            .collect();
        for f in &o.mesh.faces {
            let p = f.map(|i| w.get(i as usize).copied().unwrap_or(Vec3::ZERO));
            out.push(WorldTri {
                p,
                object: oi as u32,
            });
        }
    }
    out
}

pub(crate) const NEAR: f32 = 0.005;

/// A camera-frame triangle clipped against `z = NEAR` (Sutherland–Hodgman): the polygon's
/// corners (up to 4) and their count, to be drawn as the fan `0, j, j + 1`.
pub(crate) fn clip_near(t: [Vec3; 3]) -> ([Vec3; 4], usize) {
    let mut poly = [Vec3::ZERO; 4];
    let mut np = 0;
    for i in 0..3 {
        let (a, b) = (t[i], t[(i + 1) % 3]);
        let (ia, ib) = (a.z >= NEAR, b.z >= NEAR);
        if ia {
            poly[np] = a;
            np += 1;
        }
        if ia != ib {
            let s = (NEAR - a.z) / (b.z - a.z);
            poly[np] = a + (b - a) * s;
            np += 1;
        }
    }
    (poly, np)
}

/// Render one camera into `out` (`k.width·k.height` bytes) without noise: the noiseless
/// radiance in grey levels as f32 (for tests and the stereo renderer).
/// Z-buffer pass: per pixel the nearest triangle's index (`u32::MAX`: none), its 1/z, and the
/// triangles in camera coordinates with their plane normal and offset.
#[allow(clippy::type_complexity)]
fn rasterize_ids(
    tris: &[WorldTri],
    k: &Intrinsics,
    cam_from_world: &Pose,
) -> (Vec<f32>, Vec<u32>, Vec<([Vec3; 3], Vec3, f32)>) {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut zbuf = vec![0f32; w * h];
    let mut ids = vec![u32::MAX; w * h];
    let r = cam_from_world.rotation;
    let t = cam_from_world.translation;
    let mut cam_tris: Vec<([Vec3; 3], Vec3, f32)> = Vec::with_capacity(tris.len());
    for (ti, tri) in tris.iter().enumerate() {
        let c = tri.p.map(|p| r * p + t);
        let n = (c[1] - c[0]).cross(c[2] - c[0]);
        let len = n.length();
        if len.is_nan() || len <= 1e-14 {
            cam_tris.push((c, Vec3::ZERO, 0.0));
            continue;
        }
        let n = n / len;
        cam_tris.push((c, n, n.dot(c[0])));
        let (poly, np) = clip_near(c);
        for f in 1..np.saturating_sub(1) {
            raster_tri(
                [poly[0], poly[f], poly[f + 1]],
                k,
                ti as u32,
                &mut zbuf,
                &mut ids,
            );
        }
    }
    (zbuf, ids, cam_tris)
}

fn render_radiance(
    scene: &Scene,
    tris: &[WorldTri],
    k: &Intrinsics,
    cam_from_world: &Pose,
) -> Vec<f32> {
    radiance_and_depth(scene, tris, k, cam_from_world).0
}

/// How a scene is drawn beyond its geometry and materials. [`Look::default`] is the renderer's
/// own look (per-face Lambert, no shadows, no highlights, the `[1 2 1]` lens blur only), so
/// [`render_stereo`] gives the same bytes as before looks existed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Look {
    /// Interpolate vertex normals across faces (Phong shading; edges sharper than 35° stay
    /// creases) instead of one normal per face (faceted).
    pub smooth: bool,
    /// Hard shadows of the light: a shadow map of this `(centre, radius)` region of the world
    /// (m), seen from the light.
    pub shadows: Option<(Vec3, f32)>,
    /// Blinn–Phong highlight strength as a fraction of full scale (0: none).
    pub specular: f32,
    /// Blinn–Phong exponent.
    pub shininess: f32,
    /// Standard deviation of an extra Gaussian blur (defocus, motion), pixels (0: none).
    pub blur: f32,
}

impl Default for Look {
    fn default() -> Self {
        Look {
            smooth: false,
            shadows: None,
            specular: 0.0,
            shininess: 40.0,
            blur: 0.0,
        }
    }
}

/// Texels of the shadow map on a side.
const SHADOW_TEXELS: u32 = 1024;
/// Distance of the shadow map's camera from the region's centre, m: far enough that its
/// perspective is nearly the parallel light the shading assumes.
const SHADOW_DISTANCE: f32 = 4.0;
/// Edges between faces whose normals differ by more than this stay sharp under smooth shading.
const CREASE_COS: f32 = 0.819; // cos 35°

/// What [`Look`] needs per scene, made once for both cameras.
struct LookCtx {
    look: Look,
    /// Per world triangle, its corners' normals (world frame) when smooth.
    corner_normals: Vec<[Vec3; 3]>,
    /// The light's camera, its intrinsics and its z-buffer (1/z).
    shadow: Option<(Pose, Intrinsics, Vec<f32>)>,
}

impl LookCtx {
    fn new(scene: &Scene, tris: &[WorldTri], look: Look) -> Self {
        let corner_normals = if look.smooth {
            smooth_normals(tris)
        } else {
            Vec::new()
        };
        let shadow = look.shadows.map(|(centre, radius)| {
            let l = scene.light.normalize_or(Vec3::Z);
            let pose = look_along(centre + l * SHADOW_DISTANCE, -l, 0.0);
            let half = SHADOW_TEXELS as f32 * 0.5;
            let f = half * SHADOW_DISTANCE / radius.max(0.05);
            let k = Intrinsics {
                width: SHADOW_TEXELS,
                height: SHADOW_TEXELS,
                fx: f,
                fy: f,
                cx: half - 0.5,
                cy: half - 0.5,
            };
            let (zbuf, _, _) = rasterize_ids(tris, &k, &pose);
            (pose, k, zbuf)
        });
        LookCtx {
            look,
            corner_normals,
            shadow,
        }
    }

    /// Whether the world point `p` lies in the shadow of something nearer the light.
    fn in_shadow(&self, p: Vec3) -> bool {
        let Some((pose, k, zbuf)) = &self.shadow else {
            return false;
        };
        let q = pose.transform_point(p);
        let Some(px) = k.project(q) else {
            return false;
        };
        let (x, y) = (px.x.round(), px.y.round());
        if x < 0.0 || y < 0.0 || x >= k.width as f32 || y >= k.height as f32 {
            return false;
        }
        let stored = zbuf[y as usize * k.width as usize + x as usize];
        // A relative bias of 1e-3 is 4 mm at the map's distance: no self-shadowing speckle on
        // lit faces, and the mug's handle (7 mm thick) still casts.
        stored > (1.0 / q.z) * (1.0 + 1e-3)
    }
}

/// Corner normals of every triangle: the area-weighted mean of the normals of the faces of the
/// same object that share the corner's position and lie within the crease angle.
fn smooth_normals(tris: &[WorldTri]) -> Vec<[Vec3; 3]> {
    use std::collections::HashMap;
    let key = |o: u32, p: Vec3| {
        let q = (p * 1e5).round();
        (o, q.x as i64, q.y as i64, q.z as i64)
    };
    let face_n: Vec<Vec3> = tris
        .iter()
        .map(|t| (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]))
        .collect();
    let mut at: HashMap<(u32, i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, t) in tris.iter().enumerate() {
        for p in t.p {
            at.entry(key(t.object, p)).or_default().push(i);
        }
    }
    tris.iter()
        .enumerate()
        .map(|(i, t)| {
            let own = face_n[i].normalize_or_zero();
            t.p.map(|p| {
                let mut acc = Vec3::ZERO;
                for &j in &at[&key(t.object, p)] {
                    if face_n[j].normalize_or_zero().dot(own) >= CREASE_COS {
                        acc += face_n[j];
                    }
                }
                acc.normalize_or(own)
            })
        })
        .collect()
}

/// [`render_radiance`] and its z-buffer (1/z per pixel, 0 where nothing was hit), for renderers
/// that draw moving objects over a cached static background.
pub(crate) fn radiance_and_depth(
    scene: &Scene,
    tris: &[WorldTri],
    k: &Intrinsics,
    cam_from_world: &Pose,
) -> (Vec<f32>, Vec<f32>) {
    radiance_with_look(scene, tris, None, k, cam_from_world)
}

fn radiance_with_look(
    scene: &Scene,
    tris: &[WorldTri],
    look: Option<&LookCtx>,
    k: &Intrinsics,
    cam_from_world: &Pose,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (k.width as usize, k.height as usize);
    let (zbuf, ids, cam_tris) = rasterize_ids(tris, k, cam_from_world);
    let r = cam_from_world.rotation;
    let light = (r * scene.light).normalize_or_zero();
    let inv = cam_from_world.inverse();
    let object_from_world: Vec<Pose> = scene
        .objects
        .iter()
        .map(|o| o.world_from_object.inverse())
        .collect();
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let id = ids[i];
            if id == u32::MAX {
                out[i] = scene.background * scene.gain * (0.9 + 0.2 * y as f32 / h as f32);
                continue;
            }
            let (c, mut n, d) = cam_tris[id as usize];
            let ray = Vec3::new((x as f32 - k.cx) / k.fx, (y as f32 - k.cy) / k.fy, 1.0);
            let den = n.dot(ray);
            let p = if den.abs() > 1e-9 {
                ray * (d / den)
            } else {
                ray * (1.0 / zbuf[i].max(1e-6))
            };
            let flip = n.dot(p) > 0.0;
            if flip {
                n = -n;
            }
            let oi = tris[id as usize].object as usize;
            let o = &scene.objects[oi];
            let pw = inv.transform_point(p);
            let po = object_from_world[oi].transform_point(pw);
            let Some(lc) = look else {
                let lambert = n.dot(light).max(0.0);
                let shade = scene.ambient + (1.0 - scene.ambient) * lambert;
                out[i] = 255.0 * scene.gain * o.material.albedo * o.material.texture.at(po) * shade;
                continue;
            };
            if lc.look.smooth {
                // Barycentric weights of `p` in the camera-frame triangle.
                let cn = lc.corner_normals[id as usize].map(|v| r * v);
                let area = (c[1] - c[0]).cross(c[2] - c[0]);
                let a2 = area.length_squared().max(1e-20);
                let w0 = (c[2] - c[1]).cross(p - c[1]).dot(area) / a2;
                let w1 = (c[0] - c[2]).cross(p - c[2]).dot(area) / a2;
                let w2 = 1.0 - w0 - w1;
                let s = cn[0] * w0 + cn[1] * w1 + cn[2] * w2;
                let s = if flip { -s } else { s };
                n = s.normalize_or(n);
            }
            let lit = !lc.in_shadow(pw);
            let lambert = if lit { n.dot(light).max(0.0) } else { 0.0 };
            let shade = scene.ambient + (1.0 - scene.ambient) * lambert;
            let mut v = 255.0 * scene.gain * o.material.albedo * o.material.texture.at(po) * shade;
            if lc.look.specular > 0.0 && lambert > 0.0 {
                let half = (light - p.normalize_or_zero()).normalize_or_zero();
                let spec = n.dot(half).max(0.0).powf(lc.look.shininess);
                v += 255.0 * scene.gain * lc.look.specular * spec;
            }
            out[i] = v;
        }
    }
    (out, zbuf)
}

/// Separable Gaussian blur of `img` (`w × h`) with standard deviation `sigma`, clamped borders.
fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f32) {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let kernel: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in kernel.iter().enumerate() {
                let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                acc += kv * img[y * w + xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in kernel.iter().enumerate() {
                let yy = (y as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
                acc += kv * tmp[yy * w + x];
            }
            img[y * w + x] = acc;
        }
    }
}

pub(crate) fn raster_tri(c: [Vec3; 3], k: &Intrinsics, id: u32, zbuf: &mut [f32], ids: &mut [u32]) {
    let full = (0, 0, k.width as usize - 1, k.height as usize - 1);
    raster_region(c, k, id, full, zbuf, ids);
}

/// An edge whose barycentric weight changes by less than this per pixel does not narrow a row's
/// span (its crossing point would be ill-conditioned); the per-pixel test still applies.
const MIN_SPAN_SLOPE: f32 = 1e-3;

/// Rasterize a camera-space triangle (in front of the near plane) into the z-buffer `zbuf` and
/// face buffer `ids`, which hold only the pixels of `region` = `(x0, y0, x1, y1)` (inclusive,
/// within the image; row-major with the region's width as stride). A pixel is covered when its
/// centre has all three barycentric weights ≥ 0, and taken when its interpolated 1/z beats the
/// buffer's. Each row visits only the span the three edges allow (found analytically and
/// widened by a pixel against rounding) and tests each pixel of it exactly as a scan of the
/// whole bounding box would: the result is the same, bit for bit.
pub(crate) fn raster_region(
    c: [Vec3; 3],
    k: &Intrinsics,
    id: u32,
    region: (usize, usize, usize, usize),
    zbuf: &mut [f32],
    ids: &mut [u32],
) {
    let (rx0, ry0) = (region.0 as i64, region.1 as i64);
    let (rx1, ry1) = (region.2 as i64, region.3 as i64);
    let stride = rx1 - rx0 + 1;
    let s = c.map(|p| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, 1.0 / p.z));
    let area = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[1].1 - s[0].1) * (s[2].0 - s[0].0);
    if !area.is_finite() || area.abs() <= 1e-9 {
        return;
    }
    let minx = (s
        .iter()
        .map(|p| p.0)
        .fold(f32::MAX, f32::min)
        .ceil()
        .max(0.0) as i64)
        .max(rx0);
    let maxx = (s.iter().map(|p| p.0).fold(f32::MIN, f32::max).floor() as i64).min(rx1);
    let miny = (s
        .iter()
        .map(|p| p.1)
        .fold(f32::MAX, f32::min)
        .ceil()
        .max(0.0) as i64)
        .max(ry0);
    let maxy = (s.iter().map(|p| p.1).fold(f32::MIN, f32::max).floor() as i64).min(ry1);
    let inv_area = 1.0 / area;
    for y in miny..=maxy {
        let py = y as f32;
        let e = |a: usize, b: usize, px: f32| {
            (s[b].0 - s[a].0) * (py - s[a].1) - (s[b].1 - s[a].1) * (px - s[a].0)
        };
        // Each weight is linear in x: w(x) ≈ w(0) + slope·x.
        let (mut lo, mut hi) = (minx as f32, maxx as f32);
        for (a, b) in [(1usize, 2usize), (2, 0), (0, 1)] {
            let slope = -(s[b].1 - s[a].1) * inv_area;
            let at0 = e(a, b, 0.0) * inv_area;
            if slope >= MIN_SPAN_SLOPE {
                lo = lo.max(-at0 / slope);
            } else if slope <= -MIN_SPAN_SLOPE {
                hi = hi.min(-at0 / slope);
            }
        }
        if lo.is_nan() || hi.is_nan() {
            lo = minx as f32;
            hi = maxx as f32;
        }
        let x0 = ((lo.floor() as i64) - 1).max(minx);
        let x1 = ((hi.ceil() as i64) + 1).min(maxx);
        if x0 > x1 {
            continue;
        }
        let first = ((y - ry0) * stride + (x0 - rx0)) as usize;
        let span = first..first + (x1 - x0) as usize + 1;
        // Branch-free, so that the compiler can vectorize the span.
        for (j, (z, d)) in zbuf[span.clone()]
            .iter_mut()
            .zip(&mut ids[span])
            .enumerate()
        {
            let px = (x0 + j as i64) as f32;
            let w0 = e(1, 2, px) * inv_area;
            let w1 = e(2, 0, px) * inv_area;
            let w2 = e(0, 1, px) * inv_area;
            let iz = w0 * s[0].2 + w1 * s[1].2 + w2 * s[2].2;
            // A NaN weight makes `iz` NaN, which never wins: as in a plain scan.
            let wins = (w0 >= 0.0) & (w1 >= 0.0) & (w2 >= 0.0) & (iz > *z);
            *z = if wins { iz } else { *z };
            *d = if wins { id } else { *d };
        }
    }
}

fn finish(radiance: &[f32], w: usize, h: usize, noise: f32, rng: &mut Rng, out: &mut [u8]) {
    // [1 2 1] ⊗ [1 2 1] / 16 blur (lens), clamped borders.
    let at = |x: isize, y: isize| {
        let x = x.clamp(0, w as isize - 1) as usize;
        let y = y.clamp(0, h as isize - 1) as usize;
        radiance[y * w + x]
    };
    for y in 0..h as isize {
        for x in 0..w as isize {
            let mut acc = 0.0;
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let wgt = ((2 - dx.abs()) * (2 - dy.abs())) as f32;
                    acc += wgt * at(x + dx, y + dy);
                }
            }
            let v = acc / 16.0 + noise * rng.normal() as f32;
            out[y as usize * w + x as usize] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Render a stereo pair of `scene` into `left` and `right` (each `width·height` of the rig).
/// `frame` selects the noise sub-stream: same scene, view and frame, same bytes.
pub fn render_stereo(
    scene: &Scene,
    view: &StereoView,
    frame: u64,
    left: &mut [u8],
    right: &mut [u8],
) {
    render_stereo_look(scene, None, view, frame, left, right)
}

/// [`render_stereo`] with a [`Look`] (`None`: the renderer's own, the same bytes as
/// [`render_stereo`]).
pub fn render_stereo_look(
    scene: &Scene,
    look: Option<&Look>,
    view: &StereoView,
    frame: u64,
    left: &mut [u8],
    right: &mut [u8],
) {
    let tris = world_triangles(scene);
    let ctx = look.map(|l| LookCtx::new(scene, &tris, *l));
    let rng = Rng::new(scene.seed).fork(0x5EED_0000 + frame);
    let right_from_world = view.rig.right_from_left.compose(&view.left_from_world);
    for (k, pose, out, stream) in [
        (&view.rig.left, &view.left_from_world, left, 1u64),
        (&view.rig.right, &right_from_world, right, 2u64),
    ] {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut rad = radiance_with_look(scene, &tris, ctx.as_ref(), k, pose).0;
        if let Some(c) = &ctx {
            if c.look.blur > 0.0 {
                gaussian_blur(&mut rad, w, h, c.look.blur);
            }
        }
        finish(
            &rad,
            w,
            h,
            scene.noise,
            &mut rng.fork(stream),
            &mut out[..w * h],
        );
    }
}

/// Render one camera (no noise, no blur) as grey levels: for figures.
pub fn render_mono(scene: &Scene, k: &Intrinsics, cam_from_world: &Pose) -> Vec<u8> {
    let tris = world_triangles(scene);
    render_radiance(scene, &tris, k, cam_from_world)
        .iter()
        .map(|v| v.round().clamp(0.0, 255.0) as u8)
        .collect()
}

/// The NAO's stereo head at VGA: 543.6 px focal length (60.97° horizontal field of view),
/// centred principal point, 60 mm baseline.
pub fn nao_rig(up_in_left: Vec3) -> StereoRig {
    let k = Intrinsics {
        width: 640,
        height: 480,
        fx: 543.6,
        fy: 543.6,
        cx: 319.5,
        cy: 239.5,
    };
    StereoRig {
        left: k,
        right: k,
        right_from_left: Pose::from_translation(Vec3::new(-0.06, 0.0, 0.0)),
        up_in_left: up_in_left.normalize_or_zero(),
    }
}

/// `camera_from_world` of a camera at `eye` looking along `forward` (world z up), rolled by
/// `roll` about its optical axis; OpenCV axes (x right, y down, z forward).
pub fn look_along(eye: Vec3, forward: Vec3, roll: f32) -> Pose {
    let z = forward.normalize();
    let x0 = z.cross(Vec3::Z).normalize_or(Vec3::X);
    let y0 = z.cross(x0);
    let (s, c) = roll.sin_cos();
    let x = x0 * c + y0 * s;
    let y = z.cross(x);
    let rot = Mat3::from_cols(x, y, z).transpose();
    Pose::new(rot, -(rot * eye))
}

/// How much of an object two cameras see.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Visibility {
    /// Fraction of the object's pixels in the left image that no other object hides.
    pub left: f32,
    /// The same in the right image.
    pub right: f32,
    /// Whether the whole object projects inside both images.
    pub in_view: bool,
    /// Fraction of the object's silhouette (alone in the scene) that falls inside the left
    /// image, the rest being cut off by its border.
    pub in_image_left: f32,
    /// The same in the right image.
    pub in_image_right: f32,
    /// Pixels of the object's faces labelled `handle` that each camera sees (unhidden, in the
    /// image); 0 for meshes without that label.
    pub handle_px: [u32; 2],
}

impl Visibility {
    /// The smallest fraction of the object either camera sees: in the image and not hidden.
    pub fn seen(&self) -> f32 {
        (self.left * self.in_image_left).min(self.right * self.in_image_right)
    }
}

/// A seeded cluttered scene with (or, for negatives, without) the object.
#[derive(Clone, Debug)]
pub struct RandomScene {
    /// What is rendered.
    pub scene: Scene,
    /// The cameras.
    pub view: StereoView,
    /// The rig (same as `view.rig`).
    pub rig: StereoRig,
    /// The object's pose in the world (`None` for a negative scene).
    pub world_from_model: Option<Pose>,
    /// What each of `scene.objects` is, in order.
    pub roles: Vec<Role>,
    /// How it is drawn (`None`: the renderer's own look).
    pub look: Option<Look>,
}

/// What an object of a [`RandomScene`] is there for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The table under everything.
    Table,
    /// A wall behind the object.
    Wall,
    /// Something standing on the table.
    Clutter,
    /// Something between the camera and the object.
    Occluder,
    /// The object to find (always the last one).
    Object,
}

impl RandomScene {
    /// Draw a scene from `seed` for `object` whose `up_in_model` axis points up when it stands.
    /// With `with_object == false` everything else is drawn the same but the object is left out.
    pub fn generate(seed: u64, object: &Mesh, up_in_model: Vec3, with_object: bool) -> Self {
        let root = Rng::new(seed);
        let mut rng = root.fork(1);
        let mut u = |lo: f32, hi: f32| rng.uniform(lo as f64, hi as f64) as f32;
        let deg = core::f32::consts::PI / 180.0;
        // Object: up axis to world z, any yaw, tilt ≤ 8°, resting on the table at the origin.
        let align = glam::Quat::from_rotation_arc(up_in_model.normalize_or(Vec3::Z), Vec3::Z);
        let yaw = glam::Quat::from_rotation_z(u(0.0, 360.0) * deg);
        let tilt_axis = u(0.0, 360.0) * deg;
        let tilt = glam::Quat::from_axis_angle(
            Vec3::new(tilt_axis.cos(), tilt_axis.sin(), 0.0),
            u(0.0, 8.0) * deg,
        );
        let rot = Mat3::from_quat(tilt * yaw * align);
        let (zmin, lo, hi) =
            object
                .vertices
                .iter()
                .fold((f32::MAX, Vec3::MAX, Vec3::MIN), |(z, lo, hi), &v| {
                    let p = rot * v;
                    (z.min(p.z), lo.min(p), hi.max(p))
                });
        let world_from_model = Pose::new(rot, Vec3::new(0.0, 0.0, -zmin));
        let centre = 0.5 * (lo + hi) + Vec3::new(0.0, 0.0, -zmin);
        let radius = 0.5 * (hi - lo).truncate().length();

        // Camera: 0.15–0.40 m from the object centre, looking down 15–55°, any azimuth; the
        // aim jitters so the object is not always in the image centre.
        let dist = u(0.15, 0.40);
        let down = u(15.0, 55.0) * deg;
        let az = u(0.0, 360.0) * deg;
        let to_obj = Vec3::new(down.cos() * az.cos(), down.cos() * az.sin(), -down.sin());
        let eye = centre - to_obj * dist;
        let (jy, jp) = (u(-9.0, 9.0) * deg, u(-7.0, 7.0) * deg);
        let fwd = Mat3::from_rotation_z(jy)
            * Mat3::from_axis_angle(to_obj.cross(Vec3::Z).normalize(), jp)
            * to_obj;
        let left_from_world = look_along(eye, fwd, u(-3.0, 3.0) * deg);
        let rig = nao_rig(left_from_world.transform_vector(Vec3::Z));
        let view = StereoView {
            rig,
            left_from_world,
        };

        let mut objects = Vec::new();
        let mut roles = vec![Role::Table];
        // The table: a large textured plane.
        let table_tex = if u(0.0, 1.0) < 0.5 {
            Texture::Checker {
                scale: u(0.02, 0.09),
                contrast: u(0.1, 0.5),
            }
        } else {
            Texture::Noise {
                scale: u(0.01, 0.06),
                contrast: u(0.2, 0.7),
                seed: (seed as u32) ^ 0xA5A5,
            }
        };
        objects.push(Object {
            mesh: Mesh::cuboid(Vec3::new(1.5, 1.5, 0.01)),
            world_from_object: Pose::new(
                Mat3::from_rotation_z(u(0.0, 1.0)),
                Vec3::new(0.0, 0.0, -0.01),
            ),
            material: Material {
                albedo: u(0.25, 0.75),
                texture: table_tex,
            },
        });
        // A wall behind the object, sometimes.
        if u(0.0, 1.0) < 0.5 {
            roles.push(Role::Wall);
            let back = u(0.4, 1.0);
            let dir = Vec3::new(az.cos(), az.sin(), 0.0);
            objects.push(Object {
                mesh: Mesh::cuboid(Vec3::new(0.01, 1.5, 1.0)),
                world_from_object: Pose::new(
                    Mat3::from_rotation_z(az),
                    centre.with_z(0.0) + dir * back,
                ),
                material: Material {
                    albedo: u(0.3, 0.9),
                    texture: Texture::Noise {
                        scale: u(0.03, 0.2),
                        contrast: u(0.1, 0.5),
                        seed: (seed as u32) ^ 0x5A5A,
                    },
                },
            });
        }
        // Clutter on the table, away from the object.
        let clutter = 2 + (u(0.0, 4.0) as usize);
        for _ in 0..clutter {
            let kind = u(0.0, 3.0) as u32;
            let size = u(0.02, 0.06);
            let mesh = match kind {
                0 => Mesh::cuboid(Vec3::new(size, u(0.015, 0.06), u(0.015, 0.07))),
                1 => Mesh::cylinder(size * 0.8, u(0.03, 0.15), 24),
                _ => Mesh::lathe(
                    &[
                        (size, 0.0),
                        (size * u(0.8, 1.2), u(0.02, 0.05)),
                        (size * u(0.3, 0.6), u(0.06, 0.12)),
                        (size * u(0.2, 0.4), u(0.12, 0.2)),
                    ],
                    20,
                ),
            };
            let (mlo, _) = mesh.bounds();
            let a = u(0.0, 360.0) * deg;
            let d = radius + size * 1.5 + u(0.01, 0.35);
            let pos = Vec3::new(centre.x + d * a.cos(), centre.y + d * a.sin(), -mlo.z);
            // Keep the clutter out of the camera's own position.
            if (pos - eye).truncate().length() < size * 2.0 + 0.03 {
                continue;
            }
            roles.push(Role::Clutter);
            objects.push(Object {
                mesh,
                world_from_object: Pose::new(Mat3::from_rotation_z(u(0.0, 6.3)), pos),
                material: Material {
                    albedo: u(0.15, 0.95),
                    texture: if u(0.0, 1.0) < 0.5 {
                        Texture::Flat
                    } else {
                        Texture::Checker {
                            scale: u(0.005, 0.03),
                            contrast: u(0.1, 0.6),
                        }
                    },
                },
            });
        }
        // A partial occluder between camera and object, sometimes.
        if u(0.0, 1.0) < 0.4 {
            let horiz = (centre - eye).truncate();
            let hd = horiz.length();
            let f = u(0.35, 0.6);
            let side = horiz.perp().normalize() * u(-1.0, 1.0) * radius * 1.2;
            let base = eye.truncate() + horiz * f + side;
            let r = hd * u(0.06, 0.15);
            let height = u(0.3, 0.9) * eye.z;
            roles.push(Role::Occluder);
            let mesh = if u(0.0, 1.0) < 0.5 {
                Mesh::cylinder(r, height, 20)
            } else {
                let mut m = Mesh::cuboid(Vec3::new(r, r, height * 0.5));
                m.vertices.iter_mut().for_each(|v| v.z += height * 0.5);
                m
            };
            objects.push(Object {
                mesh,
                world_from_object: Pose::new(Mat3::from_rotation_z(u(0.0, 6.3)), base.extend(0.0)),
                material: Material {
                    albedo: u(0.15, 0.9),
                    texture: Texture::Flat,
                },
            });
        }
        let object_albedo = u(0.55, 0.95);
        if with_object {
            roles.push(Role::Object);
            objects.push(Object {
                mesh: object.clone(),
                world_from_object: world_from_model,
                material: Material {
                    albedo: object_albedo,
                    texture: Texture::Flat,
                },
            });
        }
        let el = u(30.0, 80.0) * deg;
        let laz = u(0.0, 360.0) * deg;
        let scene = Scene {
            objects,
            light: Vec3::new(el.cos() * laz.cos(), el.cos() * laz.sin(), el.sin()),
            ambient: u(0.25, 0.5),
            gain: u(0.8, 1.15),
            noise: u(1.0, 3.5),
            background: u(90.0, 200.0),
            seed: root.fork(2).next_u64(),
        };
        RandomScene {
            scene,
            view,
            rig,
            world_from_model: with_object.then_some(world_from_model),
            roles,
            look: None,
        }
    }

    /// The object's pose in the left camera (`None` for a negative scene).
    pub fn model_in_left(&self) -> Option<Pose> {
        self.world_from_model
            .map(|w| self.view.left_from_world.compose(&w))
    }

    /// How much of the object each camera sees (`None` for a negative scene).
    pub fn object_visibility(&self) -> Option<Visibility> {
        self.world_from_model?;
        // The object is the last one drawn.
        let oi = self.scene.objects.len().checked_sub(1)? as u32;
        let all = world_triangles(&self.scene);
        let alone: Vec<WorldTri> = all.iter().filter(|t| t.object == oi).cloned().collect();
        let mesh = &self.scene.objects[oi as usize].mesh;
        let model = self.model_in_left()?;
        let right_from_world = self.rig.right_from_left.compose(&self.view.left_from_world);
        let mut out = [0.0f32; 2];
        let mut in_image = [1.0f32; 2];
        let mut handle_px = [0u32; 2];
        let first = all.iter().position(|t| t.object == oi).unwrap_or(0);
        let handle = mesh.label_names.iter().position(|n| n == "handle");
        let is_handle = |t: usize| {
            handle.is_some_and(|h| {
                t >= first && mesh.labels.get(t - first).is_some_and(|&l| l as usize == h)
            })
        };
        let mut in_view = true;
        for (c, (k, pose)) in [
            (&self.rig.left, &self.view.left_from_world),
            (&self.rig.right, &right_from_world),
        ]
        .into_iter()
        .enumerate()
        {
            let (_, ids_all, _) = rasterize_ids(&all, k, pose);
            let (_, ids_alone, _) = rasterize_ids(&alone, k, pose);
            let shown = ids_alone.iter().filter(|&&i| i != u32::MAX).count();
            let seen = ids_all
                .iter()
                .filter(|&&i| i != u32::MAX && all[i as usize].object == oi)
                .count();
            out[c] = if shown == 0 {
                0.0
            } else {
                seen as f32 / shown as f32
            };
            handle_px[c] = ids_all
                .iter()
                .filter(|&&i| i != u32::MAX && is_handle(i as usize))
                .count() as u32;
            // The silhouette on a canvas twice the image's size around it.
            let big = Intrinsics {
                width: k.width * 2,
                height: k.height * 2,
                cx: k.cx + k.width as f32 * 0.5,
                cy: k.cy + k.height as f32 * 0.5,
                ..*k
            };
            let (_, ids_big, _) = rasterize_ids(&alone, &big, pose);
            let total = ids_big.iter().filter(|&&i| i != u32::MAX).count();
            if total > 0 {
                in_image[c] = shown as f32 / total as f32;
            }
            let in_cam = if c == 0 {
                model
            } else {
                self.rig.right_from_left.compose(&model)
            };
            in_view &= mesh.vertices.iter().all(|&v| {
                k.project(in_cam.transform_point(v))
                    .is_some_and(|p| k.contains(p))
            });
        }
        Some(Visibility {
            left: out[0],
            right: out[1],
            in_view,
            in_image_left: in_image[0],
            in_image_right: in_image[1],
            handle_px,
        })
    }

    /// Render frame `frame` (the noise sub-stream) into two `640·480` buffers.
    pub fn render(&self, frame: u64, left: &mut [u8], right: &mut [u8]) {
        render_stereo_look(
            &self.scene,
            self.look.as_ref(),
            &self.view,
            frame,
            left,
            right,
        );
    }
}

/// The NAO's left stereo camera for head yaw and pitch, as the robot's URDF has it
/// ([`crate::urdf_body`], not the core's head kinematics): HeadYaw at (0, 0, 0.1265) about z,
/// HeadPitch about y, the eyes at (0.056, ±0.030, 0.045) in the head frame looking along head
/// x, OpenCV axes. Returns `left_from_torso`.
pub fn left_from_torso(head_yaw: f32, head_pitch: f32) -> Pose {
    crate::urdf_body::UrdfBody::shared()
        .cameras(head_yaw, head_pitch)
        .0
        .inverse()
}

/// A [`SceneSource`] that renders a scene from a stereo view; requests of another size scale
/// the intrinsics. With `world_from_torso` set, the cameras follow the head joints of each
/// request ([`left_from_torso`]); otherwise `view.left_from_world` stays fixed.
pub struct RenderedScene {
    /// The scene.
    pub scene: Scene,
    /// The cameras (intrinsics, baseline and, without a torso pose, the fixed placement).
    pub view: StereoView,
    /// Where the robot's torso stands in the world, to mount the cameras on its head.
    pub world_from_torso: Option<Pose>,
}

impl SceneSource for RenderedScene {
    fn render(&mut self, request: &FrameRequest<'_>, left: &mut [u8], right: &mut [u8]) {
        let mut view = self.view;
        if let Some(world_from_torso) = self.world_from_torso {
            let j = request.joints;
            view.left_from_world = left_from_torso(j[0], j[1]).compose(&world_from_torso.inverse());
        }
        for k in [&mut view.rig.left, &mut view.rig.right] {
            let (sx, sy) = (
                request.width as f32 / k.width as f32,
                request.height as f32 / k.height as f32,
            );
            *k = Intrinsics {
                width: request.width as u32,
                height: request.height as u32,
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: (k.cx + 0.5) * sx - 0.5,
                cy: (k.cy + 0.5) * sy - 0.5,
            };
        }
        render_stereo(&self.scene, &view, request.index, left, right);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_in_front_is_brighter_where_lit_and_occludes_the_background() {
        let scene = Scene {
            objects: vec![Object {
                mesh: Mesh::cuboid(Vec3::splat(0.05)),
                world_from_object: Pose::IDENTITY,
                material: Material {
                    albedo: 0.8,
                    texture: Texture::Flat,
                },
            }],
            light: Vec3::new(0.0, -1.0, 0.0),
            ambient: 0.2,
            gain: 1.0,
            noise: 0.0,
            background: 20.0,
            seed: 1,
        };
        // Camera on -y looking along +y: sees the lit face.
        let cam = look_along(Vec3::new(0.0, -0.5, 0.0), Vec3::Y, 0.0);
        let k = nao_rig(Vec3::Z).left;
        let img = render_mono(&scene, &k, &cam);
        let centre = img[240 * 640 + 320];
        assert_eq!(centre, (255.0f32 * 0.8).round() as u8);
        assert!(img[0] < 30);
        // The face spans 0.1 m at 0.45 m: about 121 px wide.
        let row = &img[240 * 640..241 * 640];
        let lit = row.iter().filter(|&&v| v > 150).count();
        assert!((115..=127).contains(&lit), "{lit}");
    }

    #[test]
    fn head_cameras_follow_the_joints() {
        let eye = |yaw: f32, pitch: f32| left_from_torso(yaw, pitch).inverse().translation;
        assert!((eye(0.0, 0.0) - Vec3::new(0.056, 0.03, 0.1715)).length() < 1e-6);
        // Looking along torso x at zero angles; pitching down tilts the optical axis down.
        let axis = |yaw: f32, pitch: f32| {
            left_from_torso(yaw, pitch)
                .inverse()
                .transform_vector(Vec3::Z)
        };
        assert!((axis(0.0, 0.0) - Vec3::X).length() < 1e-6);
        assert!(axis(0.0, 0.4).z < -0.38);
        assert!(axis(0.5, 0.0).y > 0.47, "yaw left turns the view to +y");
        // The right eye is 60 mm to the right of the left one, as the rig says.
        let r = nao_rig(Vec3::Z)
            .right_from_left
            .compose(&left_from_torso(0.3, 0.2));
        let right_eye = r.inverse().translation;
        assert!((right_eye - eye(0.3, 0.2)).length() - 0.06 < 1e-5);
    }

    #[test]
    fn random_scenes_respect_the_ranges() {
        let mug = crate::mug::mug();
        for seed in 0..40 {
            let s = RandomScene::generate(seed, &mug, Vec3::Z, true);
            let p = s.model_in_left().unwrap();
            let centre = p.transform_point(Vec3::new(0.0, 0.0, 0.0475));
            let d = centre.length();
            assert!((0.13..0.43).contains(&d), "seed {seed}: distance {d}");
            let px = s.rig.left.project(centre).unwrap();
            assert!(
                s.rig.left.contains(px),
                "seed {seed}: centre off image {px}"
            );
            // Object up within 8° of world up.
            let up = p.transform_vector(Vec3::Z);
            assert!(up.dot(s.rig.up_in_left) > (8.5f32).to_radians().cos());
            // Looking down 15–55° (optical axis vs horizontal), within the aim jitter.
            let down = (-s.rig.up_in_left.z).asin().to_degrees();
            assert!((6.0..64.0).contains(&down), "seed {seed}: down {down}");
            assert!(RandomScene::generate(seed, &mug, Vec3::Z, false)
                .model_in_left()
                .is_none());
        }
    }
}

#[cfg(test)]
mod raster_tests {
    use super::*;
    use proptest::prelude::*;

    /// The plain scan of the whole bounding box the span rasterizer must match bit for bit.
    fn bbox_scan(c: [Vec3; 3], k: &Intrinsics, id: u32, zbuf: &mut [f32], ids: &mut [u32]) {
        let (w, h) = (k.width as i64, k.height as i64);
        let s = c.map(|p| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, 1.0 / p.z));
        let area = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[1].1 - s[0].1) * (s[2].0 - s[0].0);
        if !area.is_finite() || area.abs() <= 1e-9 {
            return;
        }
        let minx = s
            .iter()
            .map(|p| p.0)
            .fold(f32::MAX, f32::min)
            .ceil()
            .max(0.0) as i64;
        let maxx = (s.iter().map(|p| p.0).fold(f32::MIN, f32::max).floor() as i64).min(w - 1);
        let miny = s
            .iter()
            .map(|p| p.1)
            .fold(f32::MAX, f32::min)
            .ceil()
            .max(0.0) as i64;
        let maxy = (s.iter().map(|p| p.1).fold(f32::MIN, f32::max).floor() as i64).min(h - 1);
        let inv_area = 1.0 / area;
        for y in miny..=maxy {
            let py = y as f32;
            for x in minx..=maxx {
                let px = x as f32;
                let e = |a: usize, b: usize| {
                    (s[b].0 - s[a].0) * (py - s[a].1) - (s[b].1 - s[a].1) * (px - s[a].0)
                };
                let w0 = e(1, 2) * inv_area;
                let w1 = e(2, 0) * inv_area;
                let w2 = e(0, 1) * inv_area;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let iz = w0 * s[0].2 + w1 * s[1].2 + w2 * s[2].2;
                let i = (y * w + x) as usize;
                if iz > zbuf[i] {
                    zbuf[i] = iz;
                    ids[i] = id;
                }
            }
        }
    }

    fn triangle() -> impl Strategy<Value = [Vec3; 3]> {
        let v =
            (-0.3f32..0.3, -0.25f32..0.25, 0.1f32..1.0).prop_map(|(x, y, z)| Vec3::new(x, y, z));
        // Random vertices, and slivers with a nearly horizontal or vertical edge.
        prop_oneof![
            [v.clone(), v.clone(), v.clone()],
            (v.clone(), v.clone(), -1e-4f32..1e-4, 0.0f32..1.0).prop_map(|(a, b, d, pick)| {
                let mut c = a;
                if pick < 0.5 {
                    c.y = a.y * (c.z / a.z) + d;
                    c.x = b.x;
                } else {
                    c.x = a.x * (c.z / a.z) + d;
                    c.y = b.y;
                }
                [a, b, c]
            }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn spans_cover_exactly_what_a_bounding_box_scan_covers(c in triangle(), depth in 0.0f32..2.0) {
            let k = Intrinsics { width: 64, height: 48, fx: 60.0, fy: 60.0, cx: 31.5, cy: 23.5 };
            // A buffer already holding something at one depth, so the z-test matters too.
            let (mut za, mut ia) = (vec![depth; 64 * 48], vec![u32::MAX; 64 * 48]);
            bbox_scan(c, &k, 7, &mut za, &mut ia);
            let (mut zb, mut ib) = (vec![depth; 64 * 48], vec![u32::MAX; 64 * 48]);
            raster_tri(c, &k, 7, &mut zb, &mut ib);
            prop_assert_eq!(&ia, &ib);
            prop_assert_eq!(
                za.iter().map(|z| z.to_bits()).collect::<Vec<_>>(),
                zb.iter().map(|z| z.to_bits()).collect::<Vec<_>>()
            );
            // Into a region of the image: the same pixels there.
            let (x0, y0, x1, y1) = (10usize, 5usize, 40usize, 30usize);
            let rw = x1 - x0 + 1;
            let n = rw * (y1 - y0 + 1);
            let (mut zr, mut ir) = (vec![depth; n], vec![u32::MAX; n]);
            raster_region(c, &k, 7, (x0, y0, x1, y1), &mut zr, &mut ir);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let i = (y - y0) * rw + x - x0;
                    prop_assert_eq!(ir[i], ia[y * 64 + x]);
                    prop_assert_eq!(zr[i].to_bits(), za[y * 64 + x].to_bits());
                }
            }
        }
    }
}
