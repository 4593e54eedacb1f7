//! Planning scenarios (`grab plan --scenario FILE.json`): the file format, its validation, and the
//! committed reachability maps it defaults to.
//!
//! A scenario is one JSON object; every key is optional except `object` (the README, section
//! "Planning scenarios", documents them). Unknown keys are errors, so that a misspelt key is not
//! silently ignored.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{leg_obstacles, object_obstacle, GraspRule, MUG_BODY, MUG_RULES};
use grab_core::joints::Arm;
use grab_core::kinematics::{forward, inverse, IkRequest};
use grab_core::plan::astar::PlannerParams;
use grab_core::plan::collision::{Cylinder, Segment};
use grab_core::reach::ShoulderPosition;
use serde::Deserialize;

use crate::cli_err;
use crate::cmd::CmdResult;

/// The committed 20 mm map of the left arm.
pub static LEFT_MAP: &[u8] = include_bytes!("../assets/reach/left_20mm.reach");
/// The committed 20 mm map of the right arm.
pub static RIGHT_MAP: &[u8] = include_bytes!("../assets/reach/right_20mm.reach");

/// The committed map of an arm.
pub fn default_map(arm: Arm) -> &'static [u8] {
    match arm {
        Arm::Left => LEFT_MAP,
        Arm::Right => RIGHT_MAP,
    }
}

/// The arm hanging at the side (how the simulated NAO starts), mirrored for the right arm.
pub fn rest_joints(arm: Arm) -> [f32; 5] {
    let s = arm.sign();
    [1.5, 0.15 * s, -1.2 * s, -0.5 * s, 0.0]
}

/// The open-list capacity the command is built with (a scenario may ask for less).
pub const MAX_OPEN_LIST: usize = 16384;

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct PoseFile {
    rotation: [[f32; 3]; 3],
    translation: [f32; 3],
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct CylinderFile {
    height: Option<f32>,
    radius: Option<f32>,
    up: Option<[f32; 3]>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct RuleFile {
    point: [f32; 3],
    direction: [f32; 3],
    max_angle_deg: f32,
    hand_up: [f32; 3],
}

#[derive(Deserialize, Debug)]
#[serde(untagged)]
enum RulesFile {
    Named(String),
    Explicit(Vec<RuleFile>),
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ObjectFile {
    pose: Option<PoseFile>,
    position: Option<[f32; 3]>,
    yaw_deg: Option<f32>,
    cylinder: Option<CylinderFile>,
    rules: Option<RulesFile>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct HandFile {
    joints: Option<[f32; 5]>,
    palm: Option<[f32; 3]>,
    dir: Option<[f32; 3]>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct FactorsFile {
    f_c0: f32,
    f_c1: f32,
    f_h0: f32,
    f_h1: f32,
    max_turn_deg: Option<f32>,
    max_deviation_deg: Option<f32>,
    max_expansions: Option<u32>,
}

#[derive(Deserialize, Debug)]
#[serde(untagged)]
enum ParamsFile {
    Named(String),
    Explicit(FactorsFile),
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ObstacleFile {
    a: [f32; 3],
    b: [f32; 3],
    radius: f32,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    arm: Option<String>,
    map: Option<String>,
    shoulder: Option<String>,
    object: ObjectFile,
    hand: Option<HandFile>,
    params: Option<ParamsFile>,
    legs: Option<bool>,
    obstacles: Option<Vec<ObstacleFile>>,
    open_list: Option<usize>,
    approach: Option<f32>,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Which arm.
    pub arm: Arm,
    /// The map file, if not the committed one.
    pub map: Option<String>,
    /// The torso posture.
    pub shoulder: ShoulderPosition,
    /// The object in the standing torso frame.
    pub object: Pose,
    /// Its grasp rules.
    pub rules: Vec<GraspRule>,
    /// The object's body as a cylinder (first of `obstacles`).
    pub object_cylinder: Cylinder,
    /// Every obstacle: the object, the legs (unless turned off), the extra ones.
    pub obstacles: Vec<Cylinder>,
    /// The extra obstacles alone.
    pub extra: Vec<Cylinder>,
    /// The arm's joints now.
    pub joints: [f32; 5],
    /// Factors and limits.
    pub params: PlannerParams,
    /// Which parameter set, by name (`table-i-1` … or `explicit`).
    pub params_name: String,
    /// Open-list entries.
    pub open_list: usize,
    /// Length of the straight final approach, m.
    pub approach: f32,
}

fn finite(what: &str, v: &[f32]) -> CmdResult<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(cli_err!("{what}: every number must be finite"))
    }
}

fn unit(what: &str, v: [f32; 3]) -> CmdResult<Vec3> {
    finite(what, &v)?;
    // In f64: the f32 length of finite components above ~1.8e19 overflows to infinity, and
    // normalising by it gave a zero "direction".
    let v = Vec3::from_array(v).as_dvec3();
    let n = v.length();
    if n < 1e-6 {
        return Err(cli_err!("{what}: a direction must not be zero"));
    }
    Ok((v / n).as_vec3())
}

/// The Table I parameter set of a name: `table-i-1` … `table-i-4`.
pub fn table_i(name: &str) -> Option<PlannerParams> {
    let f = match name {
        "table-i-1" => PlannerParams::TABLE_I_1,
        "table-i-2" => PlannerParams::TABLE_I_2,
        "table-i-3" => PlannerParams::TABLE_I_3,
        "table-i-4" => PlannerParams::TABLE_I_4,
        _ => return None,
    };
    Some(PlannerParams::with_factors(f))
}

/// Parse and validate a scenario; every error names what is wrong.
pub fn parse_scenario(text: &str) -> CmdResult<Scenario> {
    let f: ScenarioFile =
        serde_json::from_str(text).map_err(|e| cli_err!("bad scenario JSON: {e}"))?;
    let arm = match f.arm.as_deref().unwrap_or("left") {
        "left" => Arm::Left,
        "right" => Arm::Right,
        other => return Err(cli_err!("arm: {other:?} is neither \"left\" nor \"right\"")),
    };
    let shoulder_name = f.shoulder.as_deref().unwrap_or("stand");
    let shoulder = ShoulderPosition::from_name(shoulder_name).ok_or_else(|| {
        cli_err!("shoulder: {shoulder_name:?} is not one of stand, sit, lean-left, lean-right")
    })?;

    // The object's pose: a full pose, or a position and a yaw about the torso's z.
    let o = &f.object;
    let object = match (&o.pose, o.position, o.yaw_deg) {
        (Some(p), None, None) => {
            finite("object.pose.rotation", p.rotation.as_flattened())?;
            finite("object.pose.translation", &p.translation)?;
            let pose = Pose::from_rows(p.rotation, p.translation);
            if !pose.is_valid(1e-3) {
                return Err(cli_err!(
                    "object.pose.rotation is not a rotation (orthonormal, determinant 1)"
                ));
            }
            pose
        }
        (None, Some(p), yaw) => {
            finite("object.position", &p)?;
            let yaw = yaw.unwrap_or(0.0);
            finite("object.yaw_deg", &[yaw])?;
            Pose::new(Mat3::from_rotation_z(yaw.to_radians()), Vec3::from_array(p))
        }
        (Some(_), _, _) => {
            return Err(cli_err!(
                "object: give either \"pose\" or \"position\" (with \"yaw_deg\"), not both"
            ))
        }
        (None, None, _) => {
            return Err(cli_err!(
                "object: missing \"pose\" or \"position\" (the object in the standing torso frame)"
            ))
        }
    };
    let (height, radius, up) = match &o.cylinder {
        None => (MUG_BODY.0, MUG_BODY.1, Vec3::Z),
        Some(c) => {
            let h = c.height.unwrap_or(MUG_BODY.0);
            let r = c.radius.unwrap_or(MUG_BODY.1);
            finite("object.cylinder", &[h, r])?;
            if h <= 0.0 || r <= 0.0 {
                return Err(cli_err!(
                    "object.cylinder: height and radius must be positive"
                ));
            }
            let up = unit("object.cylinder.up", c.up.unwrap_or([0.0, 0.0, 1.0]))?;
            (h, r, up)
        }
    };
    let rules = match &o.rules {
        None => MUG_RULES.to_vec(),
        Some(RulesFile::Named(n)) if n == "mug" => MUG_RULES.to_vec(),
        Some(RulesFile::Named(n)) => {
            return Err(cli_err!(
                "object.rules: unknown rule set {n:?} (\"mug\", or a list of rules)"
            ))
        }
        Some(RulesFile::Explicit(list)) => {
            if list.is_empty() {
                return Err(cli_err!("object.rules: the list is empty"));
            }
            let mut out = Vec::new();
            for (i, r) in list.iter().enumerate() {
                let what = format!("object.rules[{i}]");
                finite(&what, &r.point)?;
                if !(r.max_angle_deg.is_finite()
                    && r.max_angle_deg > 0.0
                    && r.max_angle_deg <= 180.0)
                {
                    return Err(cli_err!("{what}.max_angle_deg must be in (0, 180]"));
                }
                out.push(GraspRule {
                    point: Vec3::from_array(r.point),
                    direction: unit(&format!("{what}.direction"), r.direction)?,
                    max_angle: r.max_angle_deg.to_radians(),
                    hand_up: unit(&format!("{what}.hand_up"), r.hand_up)?,
                });
            }
            out
        }
    };
    let object_cylinder = object_obstacle(&object, up, height, radius);

    let joints = match &f.hand {
        None => rest_joints(arm),
        Some(h) => match (h.joints, h.palm, h.dir) {
            (Some(q), None, None) => {
                finite("hand.joints", &q)?;
                forward(arm, &q).map_err(|e| {
                    cli_err!("hand.joints: {e:?} (the five arm joints within their limits)")
                })?;
                q
            }
            (None, Some(p), Some(d)) => {
                finite("hand.palm", &p)?;
                let d = unit("hand.dir", d)?;
                let sols = inverse(arm, &IkRequest::new(Vec3::from_array(p), d))
                    .map_err(|e| cli_err!("hand: {e:?}"))?;
                match sols.first() {
                    Some(s) => s.joints,
                    None => {
                        return Err(cli_err!(
                        "hand: the arm cannot put its palm at {p:?} with its lower arm along {d:?}"
                    ))
                    }
                }
            }
            _ => {
                return Err(cli_err!(
                    "hand: give either \"joints\" or both \"palm\" and \"dir\""
                ))
            }
        },
    };

    let (params, params_name) = match &f.params {
        None => (
            table_i("table-i-1").expect("known"),
            "table-i-1".to_string(),
        ),
        Some(ParamsFile::Named(n)) => (
            table_i(n).ok_or_else(|| {
                cli_err!("params: unknown set {n:?} (table-i-1 … table-i-4, or explicit factors)")
            })?,
            n.clone(),
        ),
        Some(ParamsFile::Explicit(x)) => {
            finite("params", &[x.f_c0, x.f_c1, x.f_h0, x.f_h1])?;
            if [x.f_c0, x.f_c1, x.f_h0, x.f_h1].iter().any(|v| *v < 0.0) {
                return Err(cli_err!("params: factors must not be negative"));
            }
            let d = PlannerParams::default();
            let deg = |what: &str, v: Option<f32>, default: f32| -> CmdResult<f32> {
                match v {
                    None => Ok(default),
                    Some(v) if v.is_finite() && v > 0.0 && v <= 180.0 => Ok(v.to_radians()),
                    Some(_) => Err(cli_err!("params.{what} must be in (0, 180]")),
                }
            };
            let p = PlannerParams {
                max_turn: deg("max_turn_deg", x.max_turn_deg, d.max_turn)?,
                max_deviation: deg("max_deviation_deg", x.max_deviation_deg, d.max_deviation)?,
                max_expansions: x.max_expansions.unwrap_or(d.max_expansions),
                ..PlannerParams::with_factors((x.f_c0, x.f_c1, x.f_h0, x.f_h1))
            };
            if p.max_expansions == 0 {
                return Err(cli_err!("params.max_expansions must be at least 1"));
            }
            (p, "explicit".to_string())
        }
    };

    let mut extra = Vec::new();
    for (i, c) in f.obstacles.iter().flatten().enumerate() {
        let what = format!("obstacles[{i}]");
        finite(&what, &c.a)?;
        finite(&what, &c.b)?;
        if !(c.radius.is_finite() && c.radius > 0.0) {
            return Err(cli_err!("{what}.radius must be positive"));
        }
        extra.push(Cylinder {
            axis: Segment {
                a: Vec3::from_array(c.a),
                b: Vec3::from_array(c.b),
            },
            radius: c.radius,
        });
    }
    let mut obstacles = vec![object_cylinder];
    if f.legs.unwrap_or(true) {
        obstacles.extend(leg_obstacles());
    }
    obstacles.extend(extra.iter().copied());
    if obstacles.len() > grab_core::plan::session::MAX_OBSTACLES {
        return Err(cli_err!(
            "obstacles: at most {} in all (the object and the legs count)",
            grab_core::plan::session::MAX_OBSTACLES
        ));
    }
    let open_list = f.open_list.unwrap_or(8192);
    if open_list == 0 || open_list > MAX_OPEN_LIST {
        return Err(cli_err!("open_list must be in 1 ..= {MAX_OPEN_LIST}"));
    }
    let approach = f.approach.unwrap_or(0.03);
    if !(approach.is_finite() && (0.0..=0.1).contains(&approach)) {
        return Err(cli_err!("approach must be in 0 ..= 0.1 m"));
    }
    Ok(Scenario {
        arm,
        map: f.map,
        shoulder,
        object,
        rules,
        object_cylinder,
        obstacles,
        extra,
        joints,
        params,
        params_name,
        open_list,
        approach,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"object": {"position": [0.12, 0.08, -0.06], "yaw_deg": 57}}"#;

    #[test]
    fn defaults_are_the_mug_the_left_arm_and_table_i_row_1() {
        let s = parse_scenario(GOOD).unwrap();
        assert_eq!(s.arm, Arm::Left);
        assert_eq!(s.shoulder, ShoulderPosition::Stand);
        assert_eq!(s.rules.len(), MUG_RULES.len());
        assert_eq!(s.obstacles.len(), 3);
        assert_eq!(s.params_name, "table-i-1");
        assert_eq!(s.joints, rest_joints(Arm::Left));
        assert_eq!(s.open_list, 8192);
    }

    #[test]
    fn every_kind_of_bad_scenario_is_an_error_that_says_what() {
        let cases: &[(&str, &str)] = &[
            ("not json", "bad scenario JSON"),
            ("{}", "missing field `object`"),
            (r#"{"object": {}}"#, "missing \"pose\" or \"position\""),
            (
                r#"{"object": {"position": [0,0,0]}, "colour": 1}"#,
                "unknown field `colour`",
            ),
            (r#"{"object": {"position": [0,0]}}"#, "bad scenario JSON"),
            (
                r#"{"object": {"position": [0,0,0], "pose": {"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,0]}}}"#,
                "not both",
            ),
            (
                r#"{"object": {"pose": {"rotation": [[1,0,0],[0,1,0],[0,0,2]], "translation": [0,0,0]}}}"#,
                "not a rotation",
            ),
            (
                r#"{"arm": "middle", "object": {"position": [0,0,0]}}"#,
                "arm",
            ),
            (
                r#"{"shoulder": "squat", "object": {"position": [0,0,0]}}"#,
                "shoulder",
            ),
            (
                r#"{"params": "table-i-9", "object": {"position": [0,0,0]}}"#,
                "unknown set",
            ),
            (
                r#"{"params": {"f_c0": -1, "f_c1": 0, "f_h0": 1, "f_h1": 0}, "object": {"position": [0,0,0]}}"#,
                "negative",
            ),
            (
                r#"{"params": {"f_c0": 1, "f_c1": 0, "f_h0": 1, "f_h1": 0, "max_turn_deg": 0}, "object": {"position": [0,0,0]}}"#,
                "max_turn_deg",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "obstacles": [{"a": [0,0,0], "b": [0,0,1], "radius": -1}]}"#,
                "radius must be positive",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "open_list": 0}"#,
                "open_list",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "open_list": 100000}"#,
                "open_list",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "hand": {"joints": [0,0,0,0.5,0]}}"#,
                "hand.joints",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "hand": {"palm": [1,0,0], "dir": [1,0,0]}}"#,
                "cannot put its palm",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "hand": {"palm": [1,0,0]}}"#,
                "both",
            ),
            (
                r#"{"object": {"position": [0,0,0], "rules": "cup"}}"#,
                "unknown rule set",
            ),
            (r#"{"object": {"position": [0,0,0], "rules": []}}"#, "empty"),
            (
                r#"{"object": {"position": [0,0,0], "rules": [{"point": [0,0,0], "direction": [0,0,0], "max_angle_deg": 10, "hand_up": [0,0,1]}]}}"#,
                "must not be zero",
            ),
            (
                r#"{"object": {"position": [0,0,0], "cylinder": {"radius": 0}}}"#,
                "positive",
            ),
            (
                r#"{"object": {"position": [0,0,0]}, "approach": 0.5}"#,
                "approach",
            ),
        ];
        for (text, want) in cases {
            match parse_scenario(text) {
                Ok(_) => panic!("{text} was accepted"),
                Err(e) => assert!(
                    e.0.contains(want),
                    "{text}: {:?} does not mention {want:?}",
                    e.0
                ),
            }
        }
    }

    /// Found while writing the scenario fuzz target (`fuzz/FINDINGS.md`), whose check that rule
    /// directions are unit fails on it: components above ~1.8e19 overflowed the f32 length, and
    /// the rule's direction came out as (0, 0, 0).
    #[test]
    fn huge_direction_components_still_give_unit_directions() {
        let s = parse_scenario(
            r#"{"object": {"position": [0.17, 0.08, -0.07],
                "cylinder": {"up": [0, 0, 3e38]},
                "rules": [{"point": [0.06,0,0.05], "direction": [1e38, 1e38, 0],
                           "max_angle_deg": 25, "hand_up": [0, -2e20, 0]}]}}"#,
        )
        .unwrap();
        let r = s.rules[0];
        assert!((r.direction - Vec3::new(1.0, 1.0, 0.0).normalize()).length() < 1e-6);
        assert_eq!(r.hand_up, -Vec3::Y);
        let axis = s.object_cylinder.axis.b - s.object_cylinder.axis.a;
        assert!(
            (axis - Vec3::new(0.0, 0.0, MUG_BODY.0)).length() < 1e-6,
            "{axis:?}"
        );
        let tiny = r#"{"object": {"position": [0,0,0], "rules": [{"point": [0,0,0],
            "direction": [1e-7, 0, 0], "max_angle_deg": 10, "hand_up": [0,0,1]}]}}"#;
        assert!(parse_scenario(tiny).is_err());
    }

    #[test]
    fn explicit_factors_rules_obstacles_and_hand() {
        let s = parse_scenario(
            r#"{"arm": "right", "shoulder": "sit", "legs": false, "open_list": 64,
                "object": {"pose": {"rotation": [[0,-1,0],[1,0,0],[0,0,1]], "translation": [0.15,-0.08,-0.07]},
                           "rules": [{"point": [0.06,0,0.05], "direction": [0,1,0], "max_angle_deg": 25, "hand_up": [-1,0,0]}]},
                "hand": {"joints": [1.5, -0.15, 1.2, 0.5, 0]},
                "params": {"f_c0": 1, "f_c1": 0.25, "f_h0": 0.5, "f_h1": 0.25, "max_expansions": 500},
                "obstacles": [{"a": [0.12,0,-0.2], "b": [0.12,0,0.1], "radius": 0.02}]}"#,
        )
        .unwrap();
        assert_eq!(s.arm, Arm::Right);
        assert_eq!(s.shoulder, ShoulderPosition::Sit);
        assert_eq!(s.obstacles.len(), 2);
        assert_eq!(s.extra.len(), 1);
        assert_eq!(s.rules.len(), 1);
        assert!((s.rules[0].max_angle - 25f32.to_radians()).abs() < 1e-6);
        assert_eq!(s.params.max_expansions, 500);
        assert_eq!(s.params_name, "explicit");
        assert!(s.params.is_admissible());
        assert_eq!(s.open_list, 64);
    }
}
