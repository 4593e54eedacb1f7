//! What the NAO's head cameras see of a [`CupWorld`], fast enough for thousands of trials.
//!
//! The picture is the mesh renderer's ([`crate::render`]): floor, a wall far behind, the
//! pedestal and, with clutter, a few seeded objects behind the cup, lit by one seeded light, a
//! `[1 2 1]` optical blur and Gaussian sensor noise. Everything but the cup is static, so per
//! camera the static radiance, its z-buffer and its blur are rendered once per head posture
//! (and image size, and pedestal place) and kept. Each frame then only
//!
//! 1. finds the cup's screen box,
//! 2. rasterizes the cup (flat-shaded: its radiance is one value per triangle) into its screen
//!    box against the cached z-buffer, so the pedestal and anything in front still hide it,
//! 3. blurs that box again, and
//! 4. adds noise from a table of normal deviates at a seeded offset per row (the cheap part of a
//!    Gaussian sensor: every frame's noise differs, drawn with one random number per row).
//!
//! When neither the head nor the cup moved since the last frame (a resting cup watched by a
//! still head, most of a trial), steps 1–3 are skipped and only the noise is new.
//!
//! The bytes depend only on the seed, the head joints, the cup's pose, the image size and the
//! frame index, never on what was cached: same seed, same bytes.

use glam::{Mat3, Vec3};
use grab_core::geometry::{Intrinsics, Pose};

use super::{CupWorld, CupWorldConfig, FLOOR_Z, PEDESTAL_RADIUS};
use crate::mug;
use crate::render::{
    clip_near, nao_rig, radiance_and_depth, raster_region, world_triangles, Material, Mesh, Object,
    Scene, Texture, NEAR,
};
use crate::rng::Rng;
use crate::scene::{FrameRequest, SceneSource};
use crate::urdf_body::UrdfBody;

/// Noise table length (a power of two); each row reads a contiguous run at a random offset.
const NOISE_TABLE: usize = 1 << 16;

/// The scene around the cup, without the cup, for a world resting its cup at `rest`.
pub fn static_scene(config: &CupWorldConfig, rest: &Pose) -> Scene {
    let root = Rng::new(config.seed);
    let mut rng = root.fork(0xC0_FFEE);
    let mut u = |lo: f32, hi: f32| rng.uniform(lo as f64, hi as f64) as f32;
    let deg = core::f32::consts::PI / 180.0;
    let mut objects = Vec::new();
    // The floor: a large textured slab whose top is the floor.
    let floor_tex = if u(0.0, 1.0) < 0.5 {
        Texture::Checker {
            scale: u(0.03, 0.1),
            contrast: u(0.1, 0.4),
        }
    } else {
        Texture::Noise {
            scale: u(0.02, 0.08),
            contrast: u(0.2, 0.6),
            seed: (config.seed as u32) ^ 0xF100,
        }
    };
    objects.push(Object {
        mesh: Mesh::cuboid(Vec3::new(1.6, 1.6, 0.01)),
        world_from_object: Pose::new(
            Mat3::from_rotation_z(u(0.0, 1.0)),
            Vec3::new(0.6, 0.0, FLOOR_Z - 0.01),
        ),
        material: Material {
            albedo: u(0.25, 0.6),
            texture: floor_tex,
        },
    });
    // A wall far ahead.
    objects.push(Object {
        mesh: Mesh::cuboid(Vec3::new(0.01, 2.0, 1.2)),
        world_from_object: Pose::from_translation(Vec3::new(u(1.0, 1.6), 0.0, FLOOR_Z + 1.2)),
        material: Material {
            albedo: u(0.3, 0.8),
            texture: Texture::Noise {
                scale: u(0.05, 0.2),
                contrast: u(0.1, 0.4),
                seed: (config.seed as u32) ^ 0x3A11,
            },
        },
    });
    // The pedestal, from the floor up to the cup's bottom.
    let base = rest.translation;
    let height = base.z - FLOOR_Z;
    let pedestal_albedo = u(0.2, 0.45);
    if height > 1e-3 {
        objects.push(Object {
            mesh: Mesh::cylinder(PEDESTAL_RADIUS, height, 24),
            world_from_object: Pose::from_translation(Vec3::new(base.x, base.y, FLOOR_Z)),
            material: Material {
                albedo: pedestal_albedo,
                texture: Texture::Flat,
            },
        });
    }
    // Clutter behind the cup, on the floor.
    if config.clutter {
        let n = 2 + (u(0.0, 3.0) as usize);
        for _ in 0..n {
            let size = u(0.03, 0.08);
            let tall = u(0.05, 0.45);
            let mesh = if u(0.0, 1.0) < 0.5 {
                let mut m = Mesh::cuboid(Vec3::new(size, u(0.02, 0.08), tall * 0.5));
                m.vertices.iter_mut().for_each(|v| v.z += tall * 0.5);
                m
            } else {
                Mesh::cylinder(size, tall, 20)
            };
            let pos = Vec3::new(u(base.x + 0.25, 0.95), u(-0.45, 0.45), FLOOR_Z);
            objects.push(Object {
                mesh,
                world_from_object: Pose::new(Mat3::from_rotation_z(u(0.0, 6.3)), pos),
                material: Material {
                    albedo: u(0.15, 0.95),
                    texture: if u(0.0, 1.0) < 0.5 {
                        Texture::Flat
                    } else {
                        Texture::Checker {
                            scale: u(0.01, 0.04),
                            contrast: u(0.1, 0.5),
                        }
                    },
                },
            });
        }
    }
    let el = u(35.0, 80.0) * deg;
    let az = u(0.0, 360.0) * deg;
    Scene {
        objects,
        light: Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()),
        ambient: u(0.25, 0.45),
        gain: u(0.85, 1.1),
        noise: u(1.0, 2.5),
        background: u(90.0, 180.0),
        seed: root.fork(0xC0_FFEF).next_u64(),
    }
}

/// The cup's surface for a seed: flat, light.
fn cup_material(seed: u64) -> Material {
    let mut rng = Rng::new(seed).fork(0xC0_FFF0);
    Material {
        albedo: rng.uniform(0.65, 0.92) as f32,
        texture: Texture::Flat,
    }
}

/// A pixel rectangle, inclusive bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Rect {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Rect {
    fn full(w: usize, h: usize) -> Rect {
        Rect {
            x0: 0,
            y0: 0,
            x1: w - 1,
            y1: h - 1,
        }
    }

    fn width(self) -> usize {
        self.x1 - self.x0 + 1
    }

    fn height(self) -> usize {
        self.y1 - self.y0 + 1
    }

    fn len(self) -> usize {
        self.width() * self.height()
    }

    /// Grown by `m` pixels, within a `w × h` image.
    fn dilate(self, m: usize, w: usize, h: usize) -> Rect {
        Rect {
            x0: self.x0.saturating_sub(m),
            y0: self.y0.saturating_sub(m),
            x1: (self.x1 + m).min(w - 1),
            y1: (self.y1 + m).min(h - 1),
        }
    }
}

/// `[1 2 1] ⊗ [1 2 1] / 16` (clamped at the borders of the `w × h` image) of the picture `src`,
/// which holds the region `from` (row-major, its own stride), for the pixels of `out` into
/// `dst` (holding `out`, its own stride). `from` must contain `out` grown by one pixel (within
/// the image). The same arithmetic for every pixel wherever the regions are, so a re-blurred
/// box matches a full blur exactly.
fn blur_region(
    src: &[f32],
    from: Rect,
    (w, h): (usize, usize),
    out: Rect,
    dst: &mut [f32],
    tmp: &mut Vec<f32>,
) {
    let ry0 = out.y0.saturating_sub(1);
    let ry1 = (out.y1 + 1).min(h - 1);
    let cols = out.width();
    let fw = from.width();
    tmp.clear();
    tmp.resize(cols * (ry1 - ry0 + 1), 0.0);
    for y in ry0..=ry1 {
        let row = &src[(y - from.y0) * fw..(y - from.y0 + 1) * fw];
        let line = &mut tmp[(y - ry0) * cols..(y - ry0 + 1) * cols];
        let at = |x: usize| x - from.x0;
        if out.x0 > 0 && out.x1 + 1 < w {
            // Interior: three shifted slices (vectorizes).
            let (l, m, r) = (
                &row[at(out.x0 - 1)..at(out.x1)],
                &row[at(out.x0)..at(out.x1) + 1],
                &row[at(out.x0 + 1)..at(out.x1 + 1) + 1],
            );
            for (((o, &l), &m), &r) in line.iter_mut().zip(l).zip(m).zip(r) {
                *o = l + 2.0 * m + r;
            }
        } else {
            for (o, x) in line.iter_mut().zip(out.x0..=out.x1) {
                let l = row[at(x.saturating_sub(1))];
                let r = row[at((x + 1).min(w - 1))];
                *o = l + 2.0 * row[at(x)] + r;
            }
        }
    }
    for y in out.y0..=out.y1 {
        let up = y.saturating_sub(1) - ry0;
        let mid = y - ry0;
        let down = (y + 1).min(h - 1) - ry0;
        let (a, b, c) = (
            &tmp[up * cols..(up + 1) * cols],
            &tmp[mid * cols..(mid + 1) * cols],
            &tmp[down * cols..(down + 1) * cols],
        );
        let line = &mut dst[(y - out.y0) * cols..(y - out.y0 + 1) * cols];
        for (((o, &a), &b), &c) in line.iter_mut().zip(a).zip(b).zip(c) {
            *o = (a + 2.0 * b + c) * (1.0 / 16.0);
        }
    }
}

/// What the static picture was rendered for: head yaw and pitch (bits), width, height and the
/// static scene's generation.
type StaticKey = (u32, u32, usize, usize, u64);

/// One camera's cache: the static scene for one head posture, and this frame's cup box.
struct CameraCache {
    key: Option<StaticKey>,
    /// Static radiance, 1/z and blurred radiance, whole image.
    bg_rad: Vec<f32>,
    bg_iz: Vec<f32>,
    bg_blur: Vec<f32>,
    /// The region the cup is drawn into (its screen box grown by two pixels) and, over it,
    /// 1/z, the nearest cup face and the radiance with the cup.
    region: Option<Rect>,
    iz: Vec<f32>,
    ids: Vec<u32>,
    rad: Vec<f32>,
    /// The blurred region (the box grown by one pixel) and its blurred radiance.
    out: Option<Rect>,
    blur: Vec<f32>,
    /// The cup pose (as bits) the box was drawn for, with the static key.
    drawn: Option<(StaticKey, [u32; 12])>,
}

impl CameraCache {
    fn new() -> Self {
        CameraCache {
            key: None,
            bg_rad: Vec::new(),
            bg_iz: Vec::new(),
            bg_blur: Vec::new(),
            region: None,
            iz: Vec::new(),
            ids: Vec::new(),
            rad: Vec::new(),
            out: None,
            blur: Vec::new(),
            drawn: None,
        }
    }
}

/// Counters of a [`CupView`]'s cache.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ViewStats {
    /// Camera images drawn.
    pub images: u64,
    /// Of those, with the static scene rendered anew (a new head posture, size or pedestal).
    pub background_renders: u64,
    /// Of those, with the cup's box taken over from the frame before (nothing moved), so that
    /// only the noise was new.
    pub cup_reused: u64,
}

/// The [`SceneSource`] of a [`CupWorld`]: the NAO's stereo head (`render::nao_rig`'s
/// intrinsics, mounted at the URDF body's optical frames for the request's head joints) looking
/// at the world.
pub struct CupView {
    world: CupWorld,
    mug: Mesh,
    cup_material: Material,
    scene: Option<(u64, Scene)>,
    cams: [CameraCache; 2],
    noise: Vec<f32>,
    noise_sigma: f32,
    tmp: Vec<f32>,
    shade: Vec<f32>,
    cam_vertices: Vec<Vec3>,
    stats: ViewStats,
}

impl CupView {
    /// A view of `world`.
    pub fn new(world: CupWorld) -> Self {
        let seed = world.config().seed;
        CupView {
            world,
            mug: mug::mug(),
            cup_material: cup_material(seed),
            scene: None,
            cams: [CameraCache::new(), CameraCache::new()],
            noise: Vec::new(),
            noise_sigma: f32::NAN,
            tmp: Vec::new(),
            shade: Vec::new(),
            cam_vertices: Vec::new(),
            stats: ViewStats::default(),
        }
    }

    /// How often the cache was used.
    pub fn stats(&self) -> ViewStats {
        self.stats
    }

    /// The whole scene as the mesh renderer's [`Scene`], the cup included as its last object
    /// at its current pose (a reference for tests and figures).
    pub fn full_scene(&mut self) -> Scene {
        let mut scene = self.static_scene().clone();
        scene.objects.push(Object {
            mesh: self.mug.clone(),
            world_from_object: self.world.cup_in_torso(),
            material: self.cup_material,
        });
        scene
    }

    fn static_scene(&mut self) -> &Scene {
        let generation = self.world.generation();
        if self.scene.as_ref().is_none_or(|(g, _)| *g != generation) {
            let config = self.world.config();
            let rest = self.world.rest_in_torso();
            self.scene = Some((generation, static_scene(&config, &rest)));
        }
        &self.scene.as_ref().expect("set above").1
    }

    /// `(intrinsics, camera_from_world)` of both cameras for a request: the URDF body's optical
    /// frames ([`UrdfBody::cameras`]) at the request's head joints, `render::nao_rig`'s
    /// intrinsics.
    pub fn cameras(request: &FrameRequest<'_>) -> [(Intrinsics, Pose); 2] {
        let rig = nao_rig(Vec3::Z);
        let j = request.joints;
        let (left, right) = UrdfBody::shared().cameras(j[0], j[1]);
        let (left, right) = (left.inverse(), right.inverse());
        let scale = |k: Intrinsics| {
            let (sx, sy) = (
                request.width as f32 / k.width as f32,
                request.height as f32 / k.height as f32,
            );
            Intrinsics {
                width: request.width as u32,
                height: request.height as u32,
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: (k.cx + 0.5) * sx - 0.5,
                cy: (k.cy + 0.5) * sy - 0.5,
            }
        };
        [(scale(rig.left), left), (scale(rig.right), right)]
    }

    /// Draw the noiseless, blurred picture of camera `c` (0 left, 1 right): the cached static
    /// picture, and over it the cup's blurred box.
    fn draw(
        &mut self,
        c: usize,
        request: &FrameRequest<'_>,
        k: &Intrinsics,
        cam_from_world: &Pose,
    ) {
        let (w, h) = (request.width, request.height);
        let generation = self.world.generation();
        let key = (
            request.joints[0].to_bits(),
            request.joints[1].to_bits(),
            w,
            h,
            generation,
        );
        if self.cams[c].key != Some(key) {
            let scene = self.static_scene().clone();
            let tris = world_triangles(&scene);
            let (rad, iz) = radiance_and_depth(&scene, &tris, k, cam_from_world);
            let cam = &mut self.cams[c];
            let full = Rect::full(w, h);
            cam.bg_blur.clear();
            cam.bg_blur.resize(w * h, 0.0);
            blur_region(&rad, full, (w, h), full, &mut cam.bg_blur, &mut self.tmp);
            cam.bg_rad = rad;
            cam.bg_iz = iz;
            cam.key = Some(key);
            self.stats.background_renders += 1;
        }
        self.stats.images += 1;
        let cup = self.world.cup_in_torso();
        let mut bits = [0u32; 12];
        for (b, v) in bits.iter_mut().zip(
            cup.rotation
                .to_cols_array()
                .iter()
                .chain(cup.translation.to_array().iter()),
        ) {
            *b = v.to_bits();
        }
        let cam = &mut self.cams[c];
        if cam.drawn == Some((key, bits)) {
            // Nothing moved: last frame's box is this frame's.
            self.stats.cup_reused += 1;
            return;
        }
        cam.drawn = Some((key, bits));
        cam.region = None;
        cam.out = None;
        // The cup in camera coordinates and its screen box.
        let cam_from_cup = cam_from_world.compose(&cup);
        self.cam_vertices.clear();
        self.cam_vertices.extend(
            self.mug
                .vertices
                .iter()
                .map(|&v| cam_from_cup.transform_point(v)),
        );
        let mut behind = false;
        let (mut ux0, mut uy0, mut ux1, mut uy1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in &self.cam_vertices {
            if p.z < NEAR {
                behind = true;
                break;
            }
            let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            ux0 = ux0.min(u);
            uy0 = uy0.min(v);
            ux1 = ux1.max(u);
            uy1 = uy1.max(v);
        }
        let rect = if behind {
            Rect::full(w, h)
        } else if ux1 >= 0.0 && uy1 >= 0.0 && ux0 <= (w - 1) as f32 && uy0 <= (h - 1) as f32 {
            Rect {
                x0: ux0.floor().max(0.0) as usize,
                y0: uy0.floor().max(0.0) as usize,
                x1: (ux1.ceil() as usize).min(w - 1),
                y1: (uy1.ceil() as usize).min(h - 1),
            }
        } else {
            return; // the cup is out of view
        };
        let out = rect.dilate(1, w, h);
        let region = rect.dilate(2, w, h);
        cam.iz.clear();
        cam.ids.clear();
        cam.ids.resize(region.len(), u32::MAX);
        for y in region.y0..=region.y1 {
            cam.iz
                .extend_from_slice(&cam.bg_iz[y * w + region.x0..y * w + region.x1 + 1]);
        }
        // Shade per face (flat material) and rasterize the front faces.
        let scene = &self.scene.as_ref().expect("drawn above").1;
        let light = cam_from_world
            .transform_vector(scene.light)
            .normalize_or_zero();
        let albedo = 255.0 * scene.gain * self.cup_material.albedo;
        self.shade.clear();
        for (fi, f) in self.mug.faces.iter().enumerate() {
            let t = f.map(|i| self.cam_vertices[i as usize]);
            let n = (t[1] - t[0]).cross(t[2] - t[0]);
            let len = n.length();
            if len.is_nan() || len <= 1e-14 {
                self.shade.push(0.0);
                continue;
            }
            let mut n = n / len;
            // The mug is closed and its faces turn counter-clockwise seen from outside: a face
            // turned away from the camera is always hidden behind a front face.
            let back = n.dot(t[0]) > 0.0;
            if back {
                n = -n;
            }
            let lambert = n.dot(light).max(0.0);
            self.shade
                .push(albedo * (scene.ambient + (1.0 - scene.ambient) * lambert));
            if back {
                continue;
            }
            let (poly, np) = clip_near(t);
            for j in 1..np.saturating_sub(1) {
                raster_region(
                    [poly[0], poly[j], poly[j + 1]],
                    k,
                    fi as u32,
                    (region.x0, region.y0, region.x1, region.y1),
                    &mut cam.iz,
                    &mut cam.ids,
                );
            }
        }
        // The radiance with the cup over the region, then its blur over the box.
        cam.rad.clear();
        let rw = region.width();
        for y in region.y0..=region.y1 {
            let bg = &cam.bg_rad[y * w + region.x0..y * w + region.x1 + 1];
            let ids = &cam.ids[(y - region.y0) * rw..(y - region.y0 + 1) * rw];
            cam.rad.extend(bg.iter().zip(ids).map(|(&b, &id)| {
                if id == u32::MAX {
                    b
                } else {
                    self.shade[id as usize]
                }
            }));
        }
        cam.blur.clear();
        cam.blur.resize(out.len(), 0.0);
        blur_region(&cam.rad, region, (w, h), out, &mut cam.blur, &mut self.tmp);
        cam.region = Some(region);
        cam.out = Some(out);
    }

    /// Noise into `out` from camera `c`'s picture.
    fn expose(&mut self, c: usize, request: &FrameRequest<'_>, seed: u64, out: &mut [u8]) {
        let (w, h) = (request.width, request.height);
        let mut rng = Rng::new(seed)
            .fork(0xF00D_0000 + request.index)
            .fork(c as u64 + 1);
        let cam = &self.cams[c];
        let quantize = |dst: &mut [u8], src: &[f32], noise: &[f32]| {
            for ((o, &v), &n) in dst.iter_mut().zip(src).zip(noise) {
                // Through i32: a saturating f32 → u8 cast does not vectorize.
                *o = (v + n + 0.5).clamp(0.0, 255.0) as i32 as u8;
            }
        };
        for y in 0..h {
            let off = rng.below(NOISE_TABLE as u64) as usize;
            let noise = &self.noise[off..off + w];
            let bg = &cam.bg_blur[y * w..(y + 1) * w];
            let dst = &mut out[y * w..(y + 1) * w];
            match cam.out {
                Some(r) if (r.y0..=r.y1).contains(&y) => {
                    let box_row = &cam.blur[(y - r.y0) * r.width()..(y - r.y0 + 1) * r.width()];
                    quantize(&mut dst[..r.x0], &bg[..r.x0], &noise[..r.x0]);
                    quantize(&mut dst[r.x0..=r.x1], box_row, &noise[r.x0..=r.x1]);
                    quantize(&mut dst[r.x1 + 1..], &bg[r.x1 + 1..], &noise[r.x1 + 1..]);
                }
                _ => quantize(dst, bg, noise),
            }
        }
    }

    /// The noiseless blurred radiance of both cameras for a request (for tests).
    #[cfg(test)]
    pub(crate) fn noiseless(&mut self, request: &FrameRequest<'_>) -> [Vec<f32>; 2] {
        let (w, h) = (request.width, request.height);
        let mut pictures = [Vec::new(), Vec::new()];
        for (c, (k, pose)) in CupView::cameras(request).into_iter().enumerate() {
            self.draw(c, request, &k, &pose);
            let cam = &self.cams[c];
            let mut p = cam.bg_blur.clone();
            if let Some(r) = cam.out {
                for y in r.y0..=r.y1 {
                    p[y * w + r.x0..y * w + r.x1 + 1].copy_from_slice(
                        &cam.blur[(y - r.y0) * r.width()..(y - r.y0 + 1) * r.width()],
                    );
                }
            }
            debug_assert_eq!(p.len(), w * h);
            pictures[c] = p;
        }
        pictures
    }

    /// The nearest cup face at pixel `(x, y)` of camera `c` in the last frame drawn.
    #[cfg(test)]
    fn cup_face_at(&self, c: usize, x: usize, y: usize) -> Option<u32> {
        let r = self.cams[c].region?;
        if !(r.x0..=r.x1).contains(&x) || !(r.y0..=r.y1).contains(&y) {
            return None;
        }
        let id = self.cams[c].ids[(y - r.y0) * r.width() + x - r.x0];
        (id != u32::MAX).then_some(id)
    }
}

impl SceneSource for CupView {
    fn render(&mut self, request: &FrameRequest<'_>, left: &mut [u8], right: &mut [u8]) {
        let (w, h) = (request.width, request.height);
        if w == 0 || h == 0 {
            return;
        }
        let (sigma, seed) = {
            let s = self.static_scene();
            (s.noise, s.seed)
        };
        if self.noise.len() < NOISE_TABLE + w || self.noise_sigma != sigma {
            let mut rng = Rng::new(seed).fork(0x7AB1E);
            self.noise = (0..NOISE_TABLE + w)
                .map(|_| rng.normal() as f32 * sigma)
                .collect();
            self.noise_sigma = sigma;
        }
        for (c, ((k, pose), out)) in CupView::cameras(request)
            .into_iter()
            .zip([left, right])
            .enumerate()
        {
            self.draw(c, request, &k, &pose);
            self.expose(c, request, seed, &mut out[..w * h]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp_world::CupWorldConfig;
    use grab_core::joints::JOINT_COUNT;
    use grab_core::time::Instant;

    fn joints(yaw: f32, pitch: f32) -> [f32; JOINT_COUNT] {
        let mut j = crate::world::initial_posture();
        j[0] = yaw;
        j[1] = pitch;
        j
    }

    fn request(j: &[f32; JOINT_COUNT], index: u64) -> FrameRequest<'_> {
        FrameRequest {
            time: Instant::from_micros(index * 33_333),
            index,
            width: 640,
            height: 480,
            joints: j,
        }
    }

    fn render(view: &mut CupView, j: &[f32; JOINT_COUNT], index: u64) -> (Vec<u8>, Vec<u8>) {
        let (mut l, mut r) = (vec![0u8; 640 * 480], vec![0u8; 640 * 480]);
        view.render(&request(j, index), &mut l, &mut r);
        (l, r)
    }

    #[test]
    fn same_seed_same_bytes_whatever_was_cached_before() {
        let world = CupWorld::new(CupWorldConfig::default());
        let mut view = CupView::new(world.clone());
        let a = joints(0.0, 0.5);
        let b = joints(0.2, 0.3);
        let first = render(&mut view, &a, 7);
        // Another head posture, another frame, the cup moved and back: then frame 7 again.
        render(&mut view, &b, 8);
        let rest = world.cup_in_torso();
        let mut moved = rest;
        moved.translation.y -= 0.05;
        world.set_cup_in_torso(moved);
        let elsewhere = render(&mut view, &a, 7);
        assert_ne!(elsewhere, first);
        world.set_cup_in_torso(rest);
        render(&mut view, &a, 9);
        assert_eq!(render(&mut view, &a, 7), first);
        // Both cameras: the first posture, the second, the moved pedestal, the pedestal back.
        assert_eq!(view.stats().background_renders, 8, "{:?}", view.stats());
        assert_eq!(view.stats().images, 10);
        // The same posture and cup again and again: only the noise is new.
        assert_eq!(view.stats().cup_reused, 2);
        // A fresh view of a fresh world with the same seed: the same bytes.
        let mut fresh = CupView::new(CupWorld::new(CupWorldConfig::default()));
        assert_eq!(render(&mut fresh, &a, 7), first);
        // Frames differ by their noise only, and another seed is another scene.
        let next = render(&mut fresh, &a, 8);
        assert_ne!(next, first);
        let diff = next
            .0
            .iter()
            .zip(&first.0)
            .map(|(&x, &y)| (x as f32 - y as f32).abs())
            .sum::<f32>()
            / next.0.len() as f32;
        assert!(diff < 4.0, "{diff}");
        let mut seed2 = CupView::new(CupWorld::new(CupWorldConfig {
            seed: 2,
            ..CupWorldConfig::default()
        }));
        assert_ne!(render(&mut seed2, &a, 7), first);
    }

    #[test]
    fn the_fast_picture_is_the_mesh_renderers_picture() {
        let world = CupWorld::new(CupWorldConfig::default());
        let mut view = CupView::new(world.clone());
        let j = joints(0.1, 0.45);
        let req = request(&j, 0);
        let fast = view.noiseless(&req);
        let scene = view.full_scene();
        let tris = world_triangles(&scene);
        let (w, h) = (640, 480);
        for (c, (k, pose)) in CupView::cameras(&req).into_iter().enumerate() {
            let (rad, _) = radiance_and_depth(&scene, &tris, &k, &pose);
            let mut reference = vec![0.0; w * h];
            let full = Rect::full(w, h);
            blur_region(&rad, full, (w, h), full, &mut reference, &mut Vec::new());
            let off = fast[c]
                .iter()
                .zip(&reference)
                .filter(|(a, b)| (*a - *b).abs() > 1.0)
                .count();
            // Only where the cup's vertices, transformed in another order, round differently.
            assert!(off < w * h / 1000, "camera {c}: {off} pixels differ");
        }
    }

    #[test]
    fn the_cup_is_where_it_projects_in_both_images() {
        let world = CupWorld::new(CupWorldConfig::default());
        let mut view = CupView::new(world.clone());
        let centre = world
            .cup_in_torso()
            .transform_point(Vec3::new(0.0, 0.0, 0.05));
        // The head turned toward the cup and pitched down.
        let j = joints(centre.y.atan2(centre.x), 0.5);
        let req = request(&j, 0);
        view.noiseless(&req);
        let mut columns = [0.0f32; 2];
        for (c, (k, pose)) in CupView::cameras(&req).into_iter().enumerate() {
            let px = k.project(pose.transform_point(centre)).unwrap();
            assert!(k.contains(px), "camera {c}: {px}");
            let (x, y) = (px.x.round() as usize, px.y.round() as usize);
            assert!(
                view.cup_face_at(c, x, y).is_some(),
                "camera {c}: no cup at its centre"
            );
            // Its body spans about 2·37.5 mm at its distance.
            let d = pose.transform_point(centre).z;
            let half = (k.fx * 0.0375 / d) as usize;
            assert!((x - half + 3..x + half - 3).all(|x| view.cup_face_at(c, x, y).is_some()));
            assert_eq!(view.cup_face_at(c, x + half + 25, y), None);
            columns[c] = px.x;
        }
        // The right camera sees it further left (positive disparity).
        assert!(columns[0] - columns[1] > 20.0, "{columns:?}");
    }
}
