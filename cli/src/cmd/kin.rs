//! `grab fk` and `grab ik`: arm kinematics in the torso frame.

use clap::{Args, ValueEnum};
use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::arm::fingers;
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
#[command(
    after_help = "Prints, in the torso frame (x forward, y left, z up; metres):\n  \
palm           the URDF gripper point (l_gripper/r_gripper): (57.75, 0, -12.31) mm in the hand\n                 \
frame after WristYaw, so it depends on all five joints\n  \
reference      the reachability map's point: on the lower-arm axis 57.75 mm past the wrist\n                 \
(independent of WristYaw; palm = reference - 12.31 mm * hand z)\n  \
lower_arm_dir, elbow, wrist, hand_z (the hand frame's z axis)\n  \
fingers        the 8 phalanges of the URDF hand (joint to next joint or tip) at --hand\n\n\
Example: grab fk --arm left --joints 0.3,0.5,-1.0,-0.8,1.0"
)]
pub struct FkArgs {
    /// Which arm.
    #[arg(long, value_enum)]
    arm: ArmArg,
    /// The five joint angles in radians: ShoulderPitch,ShoulderRoll,ElbowYaw,ElbowRoll,WristYaw.
    #[arg(long, allow_hyphen_values = true)]
    joints: String,
    /// Hand opening for the fingers, as NAOqi and LoLA count it: 1 = open … 0 = closed.
    #[arg(long, default_value_t = 1.0)]
    hand: f32,
}

/// The phalanges [`fingers`] gives, in its order.
const PHALANX_NAMES: [&str; 8] = [
    "Finger11", "Finger12", "Finger13", "Finger21", "Finger22", "Finger23", "Thumb1", "Thumb2",
];

/// `grab fk`: palm, reference point, lower-arm direction, elbow and fingers in the torso frame.
pub fn run_fk(args: &FkArgs) -> CmdResult {
    let q = parse_numbers::<5>("--joints", &args.joints)?;
    if !(args.hand.is_finite() && (0.0..=1.0).contains(&args.hand)) {
        return Err(cli_err!(
            "--hand: expected a number from 0 (closed) to 1 (open), got {}",
            args.hand
        ));
    }
    let arm = args.arm.arm();
    let pose = forward(arm, &q).map_err(|e| cli_err!("--joints: {e}"))?;
    let fingers: Vec<_> = fingers(arm, &q, args.hand)
        .iter()
        .zip(PHALANX_NAMES)
        .map(|(s, name)| json!({"name": name, "from": s.a.to_array(), "to": s.b.to_array()}))
        .collect();
    let v = json!({
        "palm": pose.palm.to_array(),
        "lower_arm_dir": pose.lower_arm_dir.to_array(),
        "elbow": pose.elbow.to_array(),
        "wrist": pose.wrist.to_array(),
        "reference": pose.reference.to_array(),
        "hand_z": pose.hand.rotation.z_axis.to_array(),
        "hand_opening": args.hand,
        "fingers": fingers,
    });
    println!("{v}");
    Ok(())
}

/// Arguments of `grab ik`.
#[derive(Args, Debug)]
#[command(
    after_help = "The palm is grab fk's palm (the URDF gripper point); grab fk of the printed \
joints gives it back within 0.1 mm.\n\nExample: grab ik --arm left --palm 0.19219,0.16288,0.10227 \
--dir 0.62,0.38,-0.69"
)]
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
    /// Without it the hand's roll is free and palm and direction are solved exactly (five
    /// equations, five joints) where the arm can.
    #[arg(long, allow_hyphen_values = true)]
    up: Option<String>,
    /// The palm goes where asked (within 0.1 mm); the lower arm may deviate from --dir by at most
    /// this many degrees (with --up, or where no exact solution lies within the limits).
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
            "palm_error_m": s.position_error,
            "dir_error_rad": s.dir_error,
            "solutions": sols.iter().map(|s| json!({
                "joints": s.joints, "palm_error_m": s.position_error, "dir_error_rad": s.dir_error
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
