//! The planning scenario JSON (`grab plan --scenario`): a scenario that parses has unit rule and
//! hand-up directions, a valid object pose, finite obstacles with positive radii, arm joints
//! within their limits and its counts in range; `grab plan`'s planning and trajectory following
//! then run on it with the committed map of its arm (the map file key is not followed: no file
//! access from a fuzz input).
#![no_main]

use grab_cli::cmd::plan::{plan, CELLS};
use grab_cli::plan_scenario::{default_map, parse_scenario, MAX_OPEN_LIST};
use grab_core::kinematics::forward;
use grab_core::reach::ReachMap;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let sc = match parse_scenario(text) {
        Ok(s) => s,
        Err(e) => {
            assert!(!e.0.is_empty());
            return;
        }
    };
    let unit = |v: glam::Vec3| v.is_finite() && (v.length() - 1.0).abs() < 1e-4;
    assert!(!sc.rules.is_empty());
    for (i, r) in sc.rules.iter().enumerate() {
        assert!(r.point.is_finite());
        assert!(unit(r.direction), "rule {i} direction {:?}", r.direction);
        assert!(unit(r.hand_up), "rule {i} hand_up {:?}", r.hand_up);
        assert!(
            r.max_angle.is_finite()
                && r.max_angle > 0.0
                && r.max_angle <= std::f32::consts::PI + 1e-6
        );
    }
    assert!(sc.object.is_valid(1e-3));
    for c in &sc.obstacles {
        assert!(c.axis.a.is_finite() && c.axis.b.is_finite());
        assert!(
            c.radius.is_finite() && c.radius > 0.0,
            "radius {}",
            c.radius
        );
    }
    assert!(sc.joints.iter().all(|q| q.is_finite()));
    assert!(forward(sc.arm, &sc.joints).is_ok());
    assert!((1..=MAX_OPEN_LIST).contains(&sc.open_list));
    assert!(sc.approach.is_finite() && (0.0..=0.1).contains(&sc.approach));
    assert!(sc.params.max_expansions >= 1);

    let map = ReachMap::<CELLS>::parse(default_map(sc.arm)).expect("committed map");
    match plan(&sc, &map) {
        Ok((out, _figure)) => {
            let found = out["found"].as_bool().expect("found is a bool");
            let status = out["status"].as_str().expect("status is a string");
            assert_eq!(found, status == "found");
            assert!(serde_json::to_string(&out).is_ok());
        }
        Err(e) => assert!(!e.0.is_empty()),
    }
});
