//! `grab plan` end to end on the committed scenarios and on scenarios that cannot be planned: the
//! JSON answer and the figure.

use grab_cli::cmd::plan::{plan, CELLS};
use grab_cli::plan_scenario::{default_map, parse_scenario};
use grab_core::reach::ReachMap;

fn run(text: &str) -> (serde_json::Value, String) {
    let sc = parse_scenario(text).unwrap();
    let map = ReachMap::<CELLS>::parse(default_map(sc.arm)).unwrap();
    let (out, fig) = plan(&sc, &map).unwrap();
    (out, fig.to_svg())
}

#[test]
fn the_committed_scenarios_are_planned_and_followed() {
    for file in ["mug_front.json", "mug_obstacle.json"] {
        let text = std::fs::read_to_string(format!(
            "{}/../cli/assets/scenarios/{file}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let (out, svg) = run(&text);
        assert_eq!(out["found"], true, "{file}: {out}");
        assert_eq!(out["status"], "found");
        assert_eq!(out["optimal"], true);
        assert!(out["reason"].is_null());
        let wps = out["waypoints"].as_array().unwrap();
        assert!(wps.len() >= 4, "{file}: {} waypoints", wps.len());
        assert_eq!(wps.last().unwrap()["reference"], out["grasp"]["reference"]);
        assert!(out["nodes_expanded"].as_u64().unwrap() > 0);
        assert!(out["cost"].as_f64().unwrap() > 0.0);
        assert!(out["time_us"]["replan"].as_f64().unwrap() > 0.0);
        assert_eq!(out["trajectory"]["reached_grasp"], true, "{file}: {out}");
        assert!(svg.starts_with("<svg") && svg.contains("<polyline") && svg.contains("<circle"));
    }
}

#[test]
fn unplannable_scenarios_say_why() {
    // Far out of reach: no grasp.
    let (out, _) = run(r#"{"object": {"position": [0.6, 0.0, 0.0]}}"#);
    assert_eq!(out["found"], false);
    assert_eq!(out["status"], "no_grasp");
    assert!(out["reason"].as_str().unwrap().starts_with("no grasp"));
    // A budget of one expansion: no path, not proven.
    let (out, _) = run(
        r#"{"object": {"position": [0.12, 0.08, -0.06], "yaw_deg": 57},
            "params": {"f_c0": 1, "f_c1": 0.5, "f_h0": 1, "f_h1": 0.5, "max_expansions": 1}}"#,
    );
    assert_eq!(out["status"], "no_path");
    assert!(
        out["reason"].as_str().unwrap().starts_with("budget"),
        "{out}"
    );
    // A wall of posts between the hand and the mug: no path.
    let wall: Vec<String> = (0..14)
        .map(|k| {
            let y = -0.02 + 0.02 * k as f32;
            format!(r#"{{"a": [0.1, {y}, -0.3], "b": [0.1, {y}, 0.2], "radius": 0.012}}"#)
        })
        .collect();
    let (out, _) = run(&format!(
        r#"{{"object": {{"position": [0.12, 0.08, -0.06], "yaw_deg": 57}}, "obstacles": [{}]}}"#,
        wall.join(",")
    ));
    assert_eq!(out["found"], false, "{out}");
}
