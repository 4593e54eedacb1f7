//! Scene styles: [`RandomScene`]s that do not all look like one renderer.
//!
//! A style starts from the scene [`RandomScene::generate`] draws for a seed and changes how it
//! looks — shading, shadows, highlights, the tone and texture of table and wall, the camera's
//! exposure, noise and blur — and how much of the object shows: cut by the image border or
//! hidden behind an occluder by a given fraction. Its own draws come from a separate stream
//! of the seed, so [`SceneStyle::default`] gives exactly the scene of [`RandomScene::generate`].
//!
//! ```
//! use grab_hal_mock::style::SceneStyle;
//! let mug = grab_hal_mock::mug::mug();
//! let style = SceneStyle { cut: 0.3, ..SceneStyle::named("shadows").unwrap() };
//! let s = style.generate(5, &mug, glam::Vec3::Z, true);
//! let v = s.object_visibility().unwrap();
//! assert!((v.in_image_left - 0.7).abs() < 0.08, "{v:?}");
//! ```

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;

use crate::render::{nao_rig, Look, Material, Mesh, Object, RandomScene, Role, Texture};
use crate::rng::Rng;

/// Tone of table and wall (and the object on them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tone {
    /// As [`RandomScene::generate`] draws it.
    Drawn,
    /// Light table and wall; the object light too in half the scenes (white on white).
    Light,
    /// Dark table and wall.
    Dark,
}

/// How a styled scene differs from [`RandomScene::generate`]'s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneStyle {
    /// Smooth (interpolated-normal) shading instead of one normal per face.
    pub smooth: bool,
    /// Hard shadows.
    pub shadows: bool,
    /// Specular highlights (strength drawn per scene).
    pub specular: bool,
    /// Tone of table and wall.
    pub tone: Tone,
    /// Busy textures (stripes, photo-like collages) on table, wall and clutter, and always a wall.
    pub textured: bool,
    /// Exposure from under- to over-exposed (clipping), strong sensor noise and defocus blur.
    pub camera: bool,
    /// Each of the above drawn at random per scene (half the time each), tone too.
    pub mixed: bool,
    /// Fraction of the object (its silhouette in the left image) cut off by the image border.
    pub cut: f32,
    /// Fraction of the object (in the left image) hidden behind an occluder.
    pub hide: f32,
}

impl Default for SceneStyle {
    fn default() -> Self {
        SceneStyle {
            smooth: false,
            shadows: false,
            specular: false,
            tone: Tone::Drawn,
            textured: false,
            camera: false,
            mixed: false,
            cut: 0.0,
            hide: 0.0,
        }
    }
}

/// The named styles ([`SceneStyle::named`]).
pub const STYLE_NAMES: [&str; 9] = [
    "default", "smooth", "shadows", "glossy", "light", "dark", "textured", "camera", "mixed",
];

impl SceneStyle {
    /// A named style: `default` ([`RandomScene::generate`]), `smooth`, `shadows`, `glossy`
    /// (smooth with highlights), `light` (white on white), `dark`, `textured`, `camera`
    /// (exposure, noise, blur), `mixed` (all of them at random per scene).
    pub fn named(name: &str) -> Option<SceneStyle> {
        let d = SceneStyle::default();
        Some(match name {
            "default" => d,
            "smooth" => SceneStyle { smooth: true, ..d },
            "shadows" => SceneStyle { shadows: true, ..d },
            "glossy" => SceneStyle {
                smooth: true,
                specular: true,
                ..d
            },
            "light" => SceneStyle {
                tone: Tone::Light,
                ..d
            },
            "dark" => SceneStyle {
                tone: Tone::Dark,
                ..d
            },
            "textured" => SceneStyle {
                textured: true,
                ..d
            },
            "camera" => SceneStyle { camera: true, ..d },
            "mixed" => SceneStyle { mixed: true, ..d },
            _ => return None,
        })
    }

    /// The scene of `seed` in this style (see [`RandomScene::generate`] for the arguments).
    pub fn generate(
        &self,
        seed: u64,
        object: &Mesh,
        up_in_model: Vec3,
        with_object: bool,
    ) -> RandomScene {
        let mut s = RandomScene::generate(seed, object, up_in_model, with_object);
        if *self == SceneStyle::default() {
            return s;
        }
        let mut rng = Rng::new(seed).fork(0x0057_11E5);
        let mut st = *self;
        if st.mixed {
            st.smooth = rng.chance(0.5);
            st.shadows = rng.chance(0.5);
            st.specular = rng.chance(0.5);
            st.textured = rng.chance(0.5);
            st.camera = rng.chance(0.5);
            st.tone = match rng.below(3) {
                0 => Tone::Drawn,
                1 => Tone::Light,
                _ => Tone::Dark,
            };
        }
        let mut u = |lo: f32, hi: f32| rng.uniform(lo as f64, hi as f64) as f32;
        let (centre, radius) = object_extent(&s, object);
        // The negative scene of a seed keeps its positive's wall, occluder and aim: without the
        // object, `centre` is where it would stand.
        if st.textured || st.tone != Tone::Drawn {
            ensure_wall(&mut s, centre, &mut u);
        }
        apply_tone(&mut s, st.tone, &mut u);
        if st.textured {
            apply_textures(&mut s, &mut u, seed as u32);
        }
        let mut look = Look {
            smooth: st.smooth,
            shadows: st.shadows.then_some((centre, 0.7)),
            ..Look::default()
        };
        if st.specular {
            look.specular = u(0.25, 0.8);
            look.shininess = u(15.0, 80.0);
        }
        if st.camera {
            s.scene.gain *= u(0.45, 1.7);
            s.scene.noise = u(0.5, 8.0);
            look.blur = if u(0.0, 1.0) < 0.6 { u(0.4, 1.6) } else { 0.0 };
        }
        s.look = (look != Look::default()).then_some(look);
        if self.hide > 0.0 {
            hide(&mut s, centre, radius, self.hide.min(0.95), &mut u);
        }
        if self.cut > 0.0 {
            cut(&mut s, object, self.cut.min(0.9), &mut u);
        }
        s
    }
}

/// The object's centre and horizontal radius in the world where it stands (or would stand).
fn object_extent(s: &RandomScene, object: &Mesh) -> (Vec3, f32) {
    // Re-derive from a positive scene of the same seed when this one is negative: the object's
    // pose is drawn before anything else, so both agree.
    let (lo, hi) = object.bounds();
    let pose = s.world_from_model.unwrap_or_else(|| {
        // The table's surface is at z = 0 and the object stands at the origin.
        Pose::from_translation(Vec3::new(0.0, 0.0, -lo.z))
    });
    let pts: Vec<Vec3> = (0..8)
        .map(|k| {
            let c = Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            );
            pose.transform_point(c)
        })
        .collect();
    let (a, b) = pts
        .iter()
        .fold((Vec3::MAX, Vec3::MIN), |(a, b), &p| (a.min(p), b.max(p)));
    (0.5 * (a + b), 0.5 * (b - a).truncate().length())
}

fn ensure_wall(s: &mut RandomScene, centre: Vec3, u: &mut impl FnMut(f32, f32) -> f32) {
    if s.roles.contains(&Role::Wall) {
        return;
    }
    // Behind the object as seen from the camera.
    let eye = s.view.left_from_world.inverse().translation;
    let dir = (centre - eye)
        .truncate()
        .normalize_or(glam::Vec2::X)
        .extend(0.0);
    let az = dir.y.atan2(dir.x);
    let back = u(0.3, 0.8);
    let wall = Object {
        mesh: Mesh::cuboid(Vec3::new(0.01, 1.5, 1.0)),
        world_from_object: Pose::new(Mat3::from_rotation_z(az), centre.with_z(0.0) + dir * back),
        material: Material {
            albedo: 0.6,
            texture: Texture::Flat,
        },
    };
    s.scene.objects.insert(1, wall);
    s.roles.insert(1, Role::Wall);
}

fn apply_tone(s: &mut RandomScene, tone: Tone, u: &mut impl FnMut(f32, f32) -> f32) {
    let (lo, hi, contrast) = match tone {
        Tone::Drawn => return,
        Tone::Light => (0.78, 0.97, 0.12),
        Tone::Dark => (0.04, 0.2, 0.4),
    };
    let white_on_white = tone == Tone::Light && u(0.0, 1.0) < 0.5;
    for (o, role) in s.scene.objects.iter_mut().zip(&s.roles) {
        match role {
            Role::Table | Role::Wall => {
                o.material.albedo = u(lo, hi);
                o.material.texture = Texture::Noise {
                    scale: u(0.01, 0.1),
                    contrast: u(0.0, contrast),
                    seed: u(0.0, 65535.0) as u32,
                };
            }
            Role::Object if white_on_white => o.material.albedo = u(0.85, 0.97),
            Role::Object if tone == Tone::Dark => o.material.albedo = u(0.25, 0.9),
            _ => {}
        }
    }
    s.scene.background = 255.0 * u(lo, hi);
}

fn busy_texture(u: &mut impl FnMut(f32, f32) -> f32, seed: u32) -> Texture {
    if u(0.0, 1.0) < 0.5 {
        Texture::Stripes {
            scale: u(0.006, 0.04),
            contrast: u(0.3, 0.8),
            angle: u(0.0, 6.3),
        }
    } else {
        Texture::Collage {
            scale: u(0.08, 0.4),
            contrast: u(0.4, 0.9),
            seed,
        }
    }
}

fn apply_textures(s: &mut RandomScene, u: &mut impl FnMut(f32, f32) -> f32, seed: u32) {
    for (i, (o, role)) in s.scene.objects.iter_mut().zip(&s.roles).enumerate() {
        let sd = seed.wrapping_mul(31).wrapping_add(i as u32);
        match role {
            Role::Table | Role::Wall => o.material.texture = busy_texture(u, sd),
            Role::Clutter if u(0.0, 1.0) < 0.6 => o.material.texture = busy_texture(u, sd),
            _ => {}
        }
    }
}

/// Rotate the cameras so that `fraction` of the object's left silhouette falls off one border.
fn cut(s: &mut RandomScene, object: &Mesh, fraction: f32, u: &mut impl FnMut(f32, f32) -> f32) {
    if s.world_from_model.is_none() {
        // A negative keeps its aim: there is nothing to cut.
        let _ = object;
        return;
    }
    let side = (u(0.0, 4.0) as u32).min(3);
    // Angles of the object's extent from the optical axis, along the side's axis.
    let k = s.rig.left;
    let measure =
        |s: &RandomScene| -> f32 { s.object_visibility().map_or(1.0, |v| 1.0 - v.in_image_left) };
    let extent = |s: &RandomScene| -> (f32, f32) {
        let m = s.model_in_left().expect("positive");
        let (mut lo, mut hi) = (f32::MAX, f32::MIN);
        for &v in &object.vertices {
            let p = m.transform_point(v);
            let a = if side < 2 {
                p.x.atan2(p.z)
            } else {
                p.y.atan2(p.z)
            };
            lo = lo.min(a);
            hi = hi.max(a);
        }
        (lo, hi)
    };
    let border = |side: u32| -> f32 {
        match side {
            0 => ((k.width as f32 - 0.5 - k.cx) / k.fx).atan(),
            1 => ((-0.5 - k.cx) / k.fx).atan(),
            2 => ((k.height as f32 - 0.5 - k.cy) / k.fy).atan(),
            _ => ((-0.5 - k.cy) / k.fy).atan(),
        }
    };
    let (lo, hi) = extent(s);
    let b = border(side);
    // Move the object's image so that `fraction` of its angular extent lies past the border.
    let mut phi = if side % 2 == 0 {
        hi - b - fraction * (hi - lo)
    } else {
        lo - b + fraction * (hi - lo)
    };
    let base = s.view.left_from_world;
    for _ in 0..4 {
        let turn = if side < 2 {
            Mat3::from_rotation_y(-phi)
        } else {
            Mat3::from_rotation_x(phi)
        };
        s.view.left_from_world = Pose::new(turn, Vec3::ZERO).compose(&base);
        s.rig = nao_rig(s.view.left_from_world.transform_vector(Vec3::Z));
        s.view.rig = s.rig;
        // The silhouette is not its vertices' extent: correct by what was measured.
        let got = measure(s);
        let err = fraction - got;
        if err.abs() < 0.02 {
            break;
        }
        let step = err * (hi - lo);
        phi += if side % 2 == 0 { -step } else { step };
    }
}

/// Put a tall board between camera and object, slid sideways so that `fraction` of the
/// object's left image hides behind it. The scene's own occluder (if any) is taken away.
fn hide(
    s: &mut RandomScene,
    centre: Vec3,
    radius: f32,
    fraction: f32,
    u: &mut impl FnMut(f32, f32) -> f32,
) {
    if let Some(i) = s.roles.iter().position(|r| *r == Role::Occluder) {
        s.scene.objects.remove(i);
        s.roles.remove(i);
    }
    let eye = s.view.left_from_world.inverse().translation;
    let horiz = (centre - eye).truncate();
    let dir = horiz.normalize_or(glam::Vec2::X);
    let f = u(0.35, 0.6);
    let base = eye.truncate() + horiz * f;
    let half_w = radius * u(1.0, 1.6);
    let height = eye.z * 1.3;
    let side = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
    let lateral = dir.perp() * side;
    let mut mesh = Mesh::cuboid(Vec3::new(0.004, half_w, height * 0.5));
    mesh.vertices.iter_mut().for_each(|v| v.z += height * 0.5);
    let material = Material {
        albedo: u(0.1, 0.9),
        texture: if u(0.0, 1.0) < 0.5 {
            Texture::Flat
        } else {
            Texture::Noise {
                scale: u(0.01, 0.05),
                contrast: u(0.1, 0.5),
                seed: u(0.0, 65535.0) as u32,
            }
        },
    };
    let at = |o: f32| {
        Pose::new(
            Mat3::from_rotation_z(dir.y.atan2(dir.x)),
            (base + lateral * o).extend(0.0),
        )
    };
    // Insert before the object (the object stays last).
    let idx = s.scene.objects.len() - usize::from(s.world_from_model.is_some());
    s.scene.objects.insert(
        idx,
        Object {
            mesh,
            world_from_object: at(0.0),
            material,
        },
    );
    s.roles.insert(idx, Role::Occluder);
    if s.world_from_model.is_none() {
        // A negative: the board stands at a random slide, as in its positives.
        s.scene.objects[idx].world_from_object = at(u(0.0, 2.0) * (half_w + radius * f));
        return;
    }
    // Hidden fraction falls as the board slides out: bisect its slide.
    let hidden = |s: &RandomScene| s.object_visibility().map_or(0.0, |v| 1.0 - v.left);
    let (mut lo, mut hi) = (0.0f32, 2.0 * (half_w + radius));
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        s.scene.objects[idx].world_from_object = at(mid);
        if hidden(s) > fraction {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    s.scene.objects[idx].world_from_object = at(0.5 * (lo + hi));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_style_is_the_plain_scene_byte_for_byte() {
        let mug = crate::mug::mug();
        let a = RandomScene::generate(4, &mug, Vec3::Z, true);
        let b = SceneStyle::default().generate(4, &mug, Vec3::Z, true);
        let n = 640 * 480;
        let (mut l1, mut r1, mut l2, mut r2) = (vec![0; n], vec![0; n], vec![0; n], vec![0; n]);
        a.render(0, &mut l1, &mut r1);
        b.render(0, &mut l2, &mut r2);
        assert!(l1 == l2 && r1 == r2);
        assert!(b.look.is_none());
    }

    #[test]
    fn every_named_style_changes_the_image() {
        let mug = crate::mug::mug();
        let n = 640 * 480;
        let (mut l0, mut r0) = (vec![0; n], vec![0; n]);
        RandomScene::generate(9, &mug, Vec3::Z, true).render(0, &mut l0, &mut r0);
        for name in STYLE_NAMES.iter().skip(1) {
            let s = SceneStyle::named(name)
                .unwrap()
                .generate(9, &mug, Vec3::Z, true);
            let (mut l, mut r) = (vec![0; n], vec![0; n]);
            s.render(0, &mut l, &mut r);
            let differ = l.iter().zip(&l0).filter(|(a, b)| a != b).count();
            assert!(differ > n / 300, "{name}: {differ} pixels differ");
        }
        assert!(SceneStyle::named("nope").is_none());
    }

    #[test]
    fn shadows_darken_the_table_behind_the_object_from_the_light() {
        let mug = crate::mug::mug();
        let plain = SceneStyle::named("default")
            .unwrap()
            .generate(2, &mug, Vec3::Z, true);
        let shadowed = SceneStyle::named("shadows")
            .unwrap()
            .generate(2, &mug, Vec3::Z, true);
        let n = 640 * 480;
        let (mut a, mut b, mut r) = (vec![0u8; n], vec![0u8; n], vec![0u8; n]);
        plain.render(0, &mut a, &mut r);
        shadowed.render(0, &mut b, &mut r);
        // Shadows only ever take light away (same noise stream, same scene).
        let darker = a.iter().zip(&b).filter(|(p, s)| **s + 10 < **p).count();
        let brighter = a.iter().zip(&b).filter(|(p, s)| **s > **p + 10).count();
        assert!(darker > 500, "{darker}");
        assert_eq!(brighter, 0);
    }

    #[test]
    fn cut_and_hide_reach_their_fractions() {
        let mug = crate::mug::mug();
        for seed in 0..6 {
            for f in [0.2f32, 0.45] {
                let s = SceneStyle {
                    cut: f,
                    ..SceneStyle::default()
                }
                .generate(seed, &mug, Vec3::Z, true);
                let v = s.object_visibility().unwrap();
                assert!((1.0 - v.in_image_left - f).abs() < 0.08, "cut {f}: {v:?}");
                let s = SceneStyle {
                    hide: f,
                    ..SceneStyle::default()
                }
                .generate(seed, &mug, Vec3::Z, true);
                let v = s.object_visibility().unwrap();
                assert!((1.0 - v.left - f).abs() < 0.05, "hide {f}: {v:?}");
            }
        }
    }
}
