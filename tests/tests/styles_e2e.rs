//! The detector on scenes that do not look like the renderer it was tuned on (issue 21): the
//! calibrated decision finds fully visible mugs and rejects scenes without one in styles of
//! `grab_hal_mock::style`, and where the handle shows the turn is known and right.

use glam::Vec3;
use grab_cli::cmd::detect::detect_pair;
use grab_cli::formats::image::GrayBuf;
use grab_core::detect::pose_ops::pose_errors;
use grab_core::detect::tracker::DetectorParams;
use grab_core::model::blob::Model;
use grab_hal_mock::mug::mug;
use grab_hal_mock::render::RandomScene;
use grab_hal_mock::style::SceneStyle;

fn pair(s: &RandomScene) -> (GrayBuf, GrayBuf) {
    let (w, h) = (s.rig.left.width as usize, s.rig.left.height as usize);
    let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
    s.render(0, &mut l, &mut r);
    let g = |data| GrayBuf {
        width: w,
        height: h,
        data,
    };
    (g(l), g(r))
}

#[test]
fn the_decision_holds_across_styles_and_the_turn_is_known_where_the_handle_shows() {
    let bytes = grab_cli::cmd::model::builtin_mug_model().unwrap();
    let model = Model::from_bytes(&bytes).unwrap();
    let params = DetectorParams::default();
    let mesh = mug();
    let (mut pos, mut found, mut neg, mut alarms) = (0, 0, 0, 0);
    let (mut handle, mut turn_ok) = (0, 0);
    for name in ["shadows", "light", "textured", "camera"] {
        let style = SceneStyle::named(name).unwrap();
        let mut taken = 0;
        for seed in 500u64.. {
            if taken == 3 {
                break;
            }
            let s = style.generate(seed, &mesh, Vec3::Z, true);
            let v = s.object_visibility().unwrap();
            if !(v.in_view && v.left >= 0.95 && v.right >= 0.95) {
                continue;
            }
            taken += 1;
            let (l, r) = pair(&s);
            let d = detect_pair(&model, s.rig, &l, &r, &params).unwrap();
            let truth = s.model_in_left().unwrap();
            let e = pose_errors(&truth, &d.pose, Vec3::Z);
            let accepted =
                d.response >= params.accept && d.contrast >= params.decision.min_contrast;
            pos += 1;
            if accepted && e.translation < 0.01 {
                found += 1;
                if v.handle_px.iter().all(|&p| p >= 300) {
                    handle += 1;
                    if d.turn_known && e.about_up.abs() < 15f32.to_radians() {
                        turn_ok += 1;
                    }
                }
            }
            let n = style.generate(seed + 10_000, &mesh, Vec3::Z, false);
            let (l, r) = pair(&n);
            let d = detect_pair(&model, n.rig, &l, &r, &params).unwrap();
            neg += 1;
            if d.response >= params.accept && d.contrast >= params.decision.min_contrast {
                alarms += 1;
            }
        }
    }
    eprintln!(
        "styles: {found}/{pos} found, {alarms}/{neg} false alarms, turn right and known on \
         {turn_ok}/{handle} clearly visible handles"
    );
    assert!(found * 10 >= pos * 8, "found {found} of {pos}");
    assert!(alarms <= 1, "{alarms} false alarms of {neg}");
    assert!(
        handle >= 3 && turn_ok * 10 >= handle * 8,
        "{turn_ok} of {handle}"
    );
}
