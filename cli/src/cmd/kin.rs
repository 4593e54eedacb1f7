//! `grab fk` and `grab ik`: arm kinematics in the torso frame.

use clap::{Args, ValueEnum};
use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::{forward, inverse, IkRequest};
use serde_json::json;

use super::CmdResult;
use crate::cli_err;

/// Which arm, on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ArmArg {
    /// The robot's left arm.
    Left,
    /// The robot's right arm.
    Right,
}

impl ArmArg {
    /// The core's arm.
    pub fn arm(self) -> Arm {
        match self {
            ArmArg::Left => Arm::Left,
            ArmArg::Right => Arm::Right,
        }
    }
}

/// Parse `N` comma-separated finite numbers.
pub fn parse_numbers<const N: usize>(what: &str, s: &str) -> CmdResult<[f32; N]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(cli_err!(
            "{what}: expected {N} comma-separated numbers, got {:?}",
            s
        ));
    }
    let mut out = [0.0f32; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        let x: f32 = p
            .parse()
            .map_err(|_| cli_err!("{what}: {p:?} is not a number"))?;
        if !x.is_finite() {
            return Err(cli_err!("{what}: {p:?} is not finite"));
        }
        *o = x;
    }
    Ok(out)
}

/// Parse `X,Y,Z`.
pub fn parse_vec3(what: &str, s: &str) -> CmdResult<Vec3> {
    parse_numbers::<3>(what, s).map(Vec3::from_array)
}

/// Arguments of `grab fk`.
#[derive(Args, Debug)]
pub struct FkArgs {
    /// Which arm.
    #[arg(long, value_enum)]
    arm: ArmArg,
    /// The five joint angles in radians: ShoulderPitch,ShoulderRoll,ElbowYaw,ElbowRoll,WristYaw.
    #[arg(long, allow_hyphen_values = true)]
    joints: String,
}

/// `grab fk`: palm, lower-arm direction and elbow in the torso frame.
pub fn run_fk(args: &FkArgs) -> CmdResult {
    let q = parse_numbers::<5>("--joints", &args.joints)?;
    let pose = forward(args.arm.arm(), &q).map_err(|e| cli_err!("--joints: {e}"))?;
    let v = json!({
        "palm": pose.palm.to_array(),
        "lower_arm_dir": pose.lower_arm_dir.to_array(),
        "elbow": pose.elbow.to_array(),
        "wrist": pose.wrist.to_array(),
    });
    println!("{v}");
    Ok(())
}

/// Arguments of `grab ik`.
#[derive(Args, Debug)]
pub struct IkArgs {
    /// Which arm.
    #[arg(long, value_enum)]
    arm: ArmArg,
    /// Wanted palm point in the torso frame, metres: X,Y,Z.
    #[arg(long, allow_hyphen_values = true)]
    palm: String,
    /// Wanted lower-arm direction in the torso frame (any non-zero length): X,Y,Z.
    #[arg(long, allow_hyphen_values = true)]
    dir: String,
    /// Wanted hand "up" (the hand frame's z axis) in the torso frame, which sets WristYaw: X,Y,Z.
    /// Without it WristYaw is 0.
    #[arg(long, allow_hyphen_values = true)]
    up: Option<String>,
    /// The palm goes exactly where asked; the lower arm may deviate from --dir by at most this
    /// many degrees (four joints cannot match five numbers in general).
    #[arg(long, default_value_t = 10.0)]
    max_dir_error_deg: f32,
}

/// `grab ik`: the five joints, or `{"reachable":false}`.
pub fn run_ik(args: &IkArgs) -> CmdResult {
    let palm = parse_vec3("--palm", &args.palm)?;
    let dir = parse_vec3("--dir", &args.dir)?;
    let mut req = IkRequest::new(palm, dir);
    if let Some(up) = &args.up {
        req.hand_up = Some(parse_vec3("--up", up)?);
    }
    if !(args.max_dir_error_deg.is_finite() && args.max_dir_error_deg >= 0.0) {
        return Err(cli_err!(
            "--max-dir-error-deg must be a non-negative number"
        ));
    }
    req.max_dir_error = args.max_dir_error_deg.to_radians();
    let sols = inverse(args.arm.arm(), &req).map_err(|e| cli_err!("ik: {e}"))?;
    let v = match sols.first() {
        Some(s) => json!({
            "reachable": true,
            "joints": s.joints,
            "palm_error_m": s.palm_error,
            "dir_error_rad": s.dir_error,
            "solutions": sols.iter().map(|s| json!({
                "joints": s.joints, "palm_error_m": s.palm_error, "dir_error_rad": s.dir_error
            })).collect::<Vec<_>>(),
        }),
        None => json!({ "reachable": false }),
    };
    println!("{v}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_parse_and_bad_ones_are_rejected() {
        assert_eq!(
            parse_numbers::<3>("x", "1, -2,3.5").unwrap(),
            [1.0, -2.0, 3.5]
        );
        assert!(parse_numbers::<3>("x", "1,2").is_err());
        assert!(parse_numbers::<3>("x", "1,2,3,4").is_err());
        assert!(parse_numbers::<3>("x", "1,a,3").is_err());
        assert!(parse_numbers::<3>("x", "1,NaN,3").is_err());
        assert!(parse_numbers::<3>("x", "1,inf,3").is_err());
        assert!(parse_numbers::<3>("x", "").is_err());
    }
}
