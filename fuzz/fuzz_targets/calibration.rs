//! The stereo calibration JSON of the contracts (`grab detect --calib`): a calibration that
//! parses has positive sizes, finite positive focal lengths, finite principal points, a rotation
//! for `right_from_left` and a unit up direction, and it survives a write/read round trip.
#![no_main]

use grab_cli::formats::calib::{calibration_json, parse_calibration};
use grab_core::geometry::Intrinsics;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let rig = match parse_calibration(text) {
        Ok(r) => r,
        Err(e) => {
            assert!(!e.is_empty());
            return;
        }
    };
    for k in [rig.left, rig.right] {
        check_intrinsics(&k);
    }
    assert_eq!(
        (rig.left.width, rig.left.height),
        (rig.right.width, rig.right.height)
    );
    assert!(rig.right_from_left.is_valid(1e-3));
    assert!(rig.up_in_left.is_finite());
    assert!(
        (rig.up_in_left.length() - 1.0).abs() < 1e-5,
        "{:?}",
        rig.up_in_left
    );
    let again = parse_calibration(&calibration_json(&rig).to_string())
        .unwrap_or_else(|e| panic!("written calibration does not parse: {e}"));
    // The up direction is normalised once more; everything else comes back exactly.
    assert_eq!((again.left, again.right), (rig.left, rig.right));
    assert_eq!(again.right_from_left, rig.right_from_left);
    assert!((again.up_in_left - rig.up_in_left).length() < 1e-6);
});

fn check_intrinsics(k: &Intrinsics) {
    assert!(k.width >= 1 && k.height >= 1);
    assert!(k.fx.is_finite() && k.fx > 0.0, "fx {}", k.fx);
    assert!(k.fy.is_finite() && k.fy > 0.0, "fy {}", k.fy);
    assert!(k.cx.is_finite() && k.cy.is_finite());
}
