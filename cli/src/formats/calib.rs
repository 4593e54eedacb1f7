//! The stereo calibration file of the contracts (JSON):
//!
//! ```json
//! {"width":640,"height":480,"fx":543.6,"fy":543.6,"cx":319.5,"cy":239.5,
//!  "right_from_left":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation":[-0.06,0,0]},
//!  "up_in_left":[0.0,-0.8,0.6]}
//! ```
//!
//! Both cameras share the intrinsics unless `"right":{"fx":..,"fy":..,"cx":..,"cy":..}` is given.
//! Unknown keys are ignored.

use std::path::Path;

use glam::Vec3;
use grab_core::geometry::{Intrinsics, Pose, StereoRig};
use serde_json::{json, Value};

use crate::cli_err;
use crate::cmd::CmdResult;

/// Parse a calibration from JSON text.
///
/// ```
/// let rig = grab_cli::formats::calib::parse_calibration(r#"{"width":640,"height":480,"fx":543.6,"fy":543.6,
///   "cx":319.5,"cy":239.5,"right_from_left":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation":[-0.06,0,0]},
///   "up_in_left":[0.0,-0.8,0.6],"comment":"ignored"}"#).unwrap();
/// assert_eq!(rig.right.fx, 543.6);
/// assert!((rig.up_in_left.length() - 1.0).abs() < 1e-6);
/// ```
pub fn parse_calibration(text: &str) -> Result<StereoRig, String> {
    let v: Value = serde_json::from_str(text).map_err(|e| format!("not valid JSON: {e}"))?;
    let obj = v.as_object().ok_or("calibration must be a JSON object")?;
    let num = |o: &serde_json::Map<String, Value>, k: &str, ctx: &str| -> Result<f64, String> {
        o.get(k)
            .ok_or_else(|| format!("missing key {ctx}{k:?}"))?
            .as_f64()
            .ok_or_else(|| format!("{ctx}{k:?} must be a number"))
    };
    let size = |k: &str| -> Result<u32, String> {
        let x = num(obj, k, "")?;
        if x.fract() != 0.0 || !(1.0..=65535.0).contains(&x) {
            return Err(format!("{k:?} must be a positive integer, got {x}"));
        }
        Ok(x as u32)
    };
    let (width, height) = (size("width")?, size("height")?);
    let left = Intrinsics {
        width,
        height,
        fx: num(obj, "fx", "")? as f32,
        fy: num(obj, "fy", "")? as f32,
        cx: num(obj, "cx", "")? as f32,
        cy: num(obj, "cy", "")? as f32,
    };
    let right = match obj.get("right") {
        None | Some(Value::Null) => left,
        Some(Value::Object(r)) => Intrinsics {
            width,
            height,
            fx: num(r, "fx", "right.")? as f32,
            fy: num(r, "fy", "right.")? as f32,
            cx: num(r, "cx", "right.")? as f32,
            cy: num(r, "cy", "right.")? as f32,
        },
        Some(_) => return Err("\"right\" must be an object with fx, fy, cx, cy".into()),
    };
    let rfl = obj
        .get("right_from_left")
        .and_then(Value::as_object)
        .ok_or("missing object \"right_from_left\"")?;
    let rows = rfl
        .get("rotation")
        .and_then(Value::as_array)
        .filter(|r| r.len() == 3)
        .ok_or("right_from_left.rotation must be 3 rows of 3 numbers")?;
    let mut rot = [[0f32; 3]; 3];
    for (i, row) in rows.iter().enumerate() {
        rot[i] = vec3(row)
            .map_err(|_| "right_from_left.rotation must be 3 rows of 3 numbers".to_string())?;
    }
    let t = vec3(rfl.get("translation").unwrap_or(&Value::Null))
        .map_err(|_| "right_from_left.translation must be 3 numbers".to_string())?;
    let up = vec3(obj.get("up_in_left").unwrap_or(&Value::Null))
        .map_err(|_| "up_in_left must be 3 numbers".to_string())?;
    StereoRig::new_checked(left, right, Pose::from_rows(rot, t), Vec3::from_array(up))
        .map_err(|e| e.to_string())
}

fn vec3(v: &Value) -> Result<[f32; 3], ()> {
    let a = v.as_array().filter(|a| a.len() == 3).ok_or(())?;
    let mut out = [0f32; 3];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().ok_or(())? as f32;
    }
    Ok(out)
}

/// Read a calibration file.
pub fn read_calibration(path: &Path) -> CmdResult<StereoRig> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    parse_calibration(&text).map_err(|e| cli_err!("{}: {e}", path.display()))
}

/// The contract JSON of a calibration (`right` is written only when it differs from the left).
pub fn calibration_json(rig: &StereoRig) -> Value {
    let l = rig.left;
    let mut v = json!({
        "width": l.width, "height": l.height, "fx": l.fx, "fy": l.fy, "cx": l.cx, "cy": l.cy,
        "right_from_left": pose_json(&rig.right_from_left),
        "up_in_left": rig.up_in_left.to_array(),
    });
    let r = rig.right;
    if (r.fx, r.fy, r.cx, r.cy) != (l.fx, l.fy, l.cx, l.cy) {
        v["right"] = json!({"fx": r.fx, "fy": r.fy, "cx": r.cx, "cy": r.cy});
    }
    v
}

/// `{"rotation":[[..],[..],[..]],"translation":[x,y,z]}` (row-major rotation).
pub fn pose_json(p: &Pose) -> Value {
    json!({"rotation": p.rotation_rows(), "translation": p.translation.to_array()})
}

/// Parse `{"rotation":[[..],[..],[..]],"translation":[x,y,z]}`.
pub fn parse_pose(v: &Value) -> Result<Pose, String> {
    let rows = v
        .get("rotation")
        .and_then(Value::as_array)
        .filter(|r| r.len() == 3)
        .ok_or("rotation must be 3 rows of 3 numbers")?;
    let mut rot = [[0f32; 3]; 3];
    for (i, row) in rows.iter().enumerate() {
        rot[i] = vec3(row).map_err(|_| "rotation must be 3 rows of 3 numbers".to_string())?;
    }
    let t = vec3(v.get("translation").unwrap_or(&Value::Null))
        .map_err(|_| "translation must be 3 numbers".to_string())?;
    Ok(Pose::from_rows(rot, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"width":640,"height":480,"fx":543.6,"fy":543.6,"cx":319.5,"cy":239.5,
 "right_from_left":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation":[-0.06,0,0]},
 "up_in_left":[0.0,-0.8,0.6]}"#;

    #[test]
    fn round_trip() {
        let rig = parse_calibration(GOOD).unwrap();
        let again = parse_calibration(&calibration_json(&rig).to_string()).unwrap();
        assert_eq!(rig, again);
        let mut v: Value = serde_json::from_str(GOOD).unwrap();
        v["right"] = json!({"fx": 540.0, "fy": 541.0, "cx": 320.0, "cy": 240.0});
        let rig = parse_calibration(&v.to_string()).unwrap();
        assert_eq!(rig.right.fx, 540.0);
        assert_eq!(
            parse_calibration(&calibration_json(&rig).to_string()).unwrap(),
            rig
        );
    }

    #[test]
    fn bad_inputs_say_what_is_wrong() {
        let base: Value = serde_json::from_str(GOOD).unwrap();
        type Edit = Box<dyn Fn(&mut Value)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|v| {
                    v.as_object_mut().unwrap().remove("fx");
                }),
                "fx",
            ),
            (Box::new(|v| v["width"] = json!(0)), "width"),
            (Box::new(|v| v["width"] = json!(1.5)), "width"),
            (Box::new(|v| v["fy"] = json!("x")), "fy"),
            (Box::new(|v| v["fx"] = json!(-1.0)), "focal"),
            (
                Box::new(|v| v["right_from_left"]["rotation"] = json!([[1, 0], [0, 1]])),
                "rotation",
            ),
            (
                Box::new(|v| {
                    v["right_from_left"]["rotation"] = json!([[2, 0, 0], [0, 1, 0], [0, 0, 1]])
                }),
                "right_from_left",
            ),
            (
                Box::new(|v| v["right_from_left"]["translation"] = json!([0, 0])),
                "translation",
            ),
            (Box::new(|v| v["up_in_left"] = json!([0, 0, 0])), "up"),
            (Box::new(|v| v["right"] = json!(3)), "right"),
            (Box::new(|v| v["right"] = json!({"fx": 1.0})), "right."),
        ];
        for (f, needle) in cases {
            let mut v = base.clone();
            f(&mut v);
            let e = parse_calibration(&v.to_string()).unwrap_err();
            assert!(e.contains(needle), "{e:?} should mention {needle:?}");
        }
        assert!(parse_calibration("[1,2]").is_err());
        assert!(parse_calibration("{").is_err());
    }
}
