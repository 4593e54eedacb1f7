//! `grab reach build|query|plot`: the reachability map.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand, ValueEnum};
use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::arm::shoulder_in_torso;
use grab_core::reach::{ReachMap, ShoulderPosition};
use serde_json::json;

use super::kin::{parse_vec3, ArmArg};
use super::CmdResult;
use crate::cli_err;
use crate::figures::Rgb;
use crate::reach_gen::{generate, GenConfig};

/// Arguments of `grab reach`.
#[derive(Args, Debug)]
pub struct ReachArgs {
    #[command(subcommand)]
    command: ReachCommand,
}

#[derive(Subcommand, Debug)]
enum ReachCommand {
    /// Generate a map offline from forward kinematics (progress on stderr, summary on stdout).
    Build(BuildArgs),
    /// The cell of a point and its reachable lower-arm directions. The map indexes the reference
    /// point (`grab fk`'s "reference": on the lower-arm axis, 57.75 mm past the wrist), which
    /// the four position joints fix; the gripper palm is 12.31 mm off that axis and moves with
    /// WristYaw.
    Query(QueryArgs),
    /// Draw slices of a map and the union over the four shoulder positions (paper Fig. 4).
    Plot(PlotArgs),
}

/// A shoulder position, on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ShoulderArg {
    /// Upright (the reference frame).
    Stand,
    /// Crouched: torso 0.10 m lower, pitched 0.2 rad forward.
    Sit,
    /// Torso rolled 0.25 rad to the left about the hip.
    LeanLeft,
    /// Torso rolled 0.25 rad to the right about the hip.
    LeanRight,
}

impl ShoulderArg {
    fn position(self) -> ShoulderPosition {
        match self {
            ShoulderArg::Stand => ShoulderPosition::Stand,
            ShoulderArg::Sit => ShoulderPosition::Sit,
            ShoulderArg::LeanLeft => ShoulderPosition::LeanLeft,
            ShoulderArg::LeanRight => ShoulderPosition::LeanRight,
        }
    }
}

#[derive(Args, Debug)]
struct BuildArgs {
    /// Which arm.
    #[arg(long, value_enum)]
    arm: ArmArg,
    /// Where to write the map blob.
    #[arg(long)]
    out: PathBuf,
    /// Joint-angle step of the four position joints, degrees.
    #[arg(long, default_value_t = 0.5)]
    step_deg: f64,
    /// Cell edge, millimetres (at least 5).
    #[arg(long, default_value_t = 20.0)]
    cell_mm: f32,
    /// Worker threads (default: all cores). The bytes do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct QueryArgs {
    /// The map blob (from `grab reach build`).
    #[arg(long)]
    map: PathBuf,
    /// The map's reference point (`grab fk`'s "reference", not its "palm") in the standing
    /// torso frame, metres: X,Y,Z. The flag keeps the name of the contract.
    #[arg(long, allow_hyphen_values = true, visible_alias = "reference")]
    palm: String,
    /// Shoulder position (torso posture) the query assumes.
    #[arg(long, value_enum, default_value = "stand")]
    shoulder: ShoulderArg,
}

#[derive(Args, Debug)]
struct PlotArgs {
    /// The map blob.
    #[arg(long)]
    map: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
}

/// Run `grab reach`.
pub fn run(args: &ReachArgs) -> CmdResult {
    match &args.command {
        ReachCommand::Build(a) => build(a),
        ReachCommand::Query(a) => query(a),
        ReachCommand::Plot(a) => plot(a),
    }
}

fn arm_name(arm: Arm) -> &'static str {
    match arm {
        Arm::Left => "left",
        Arm::Right => "right",
    }
}

fn build(a: &BuildArgs) -> CmdResult {
    // Below 5 mm the map (and each worker's copy) grows past ~50 MB.
    if !(a.cell_mm.is_finite() && a.cell_mm >= 5.0) {
        return Err(cli_err!("--cell-mm must be at least 5"));
    }
    if !(a.step_deg.is_finite() && a.step_deg >= 0.01 && a.step_deg <= 20.0) {
        return Err(cli_err!("--step-deg must be between 0.01 and 20"));
    }
    let g = generate(&GenConfig {
        arm: a.arm.arm(),
        step: a.step_deg.to_radians(),
        cell_size: a.cell_mm / 1000.0,
        progress: !a.quiet,
        threads: a.threads,
    })?;
    let blob = g.to_blob();
    if let Some(dir) = a.out.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .map_err(|e| cli_err!("cannot create {}: {e}", dir.display()))?;
        }
    }
    std::fs::write(&a.out, &blob).map_err(|e| cli_err!("cannot write {}: {e}", a.out.display()))?;
    let nonempty = g.cells.iter().filter(|c| !c.is_empty()).count();
    let set_bits: usize = g.cells.iter().map(|c| c.len()).sum();
    let v = json!({
        "arm": arm_name(g.geometry.arm),
        "out": a.out.display().to_string(),
        "cells": g.geometry.cells,
        "cell_m": g.geometry.cell_size,
        "bytes": blob.len(),
        "configurations": g.configurations,
        "samples_per_joint": g.samples,
        "nonempty_cells": nonempty,
        "set_bits": set_bits,
        "seconds": g.seconds,
        "threads": a.threads.unwrap_or_else(rayon::current_num_threads),
    });
    println!("{v}");
    Ok(())
}

/// Read a map file, validated.
pub fn read_map(path: &Path) -> CmdResult<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    ReachMap::<{ usize::MAX }>::parse(&bytes).map_err(|e| cli_err!("{}: {e}", path.display()))?;
    Ok(bytes)
}

fn query(a: &QueryArgs) -> CmdResult {
    let palm = parse_vec3("--palm", &a.palm)?;
    let bytes = read_map(&a.map)?;
    let map = ReachMap::<{ usize::MAX }>::parse(&bytes).map_err(|e| cli_err!("{e}"))?;
    let shoulder = a.shoulder.position();
    let v = match map.directions_at(palm, shoulder) {
        Some((c, set)) => {
            let dirs: Vec<[f32; 3]> = set
                .iter()
                .map(|i| map.direction_in_standing(i, shoulder).to_array())
                .collect();
            json!({
                "cell": [c.i, c.j, c.k],
                "directions": dirs,
                "indices": set.iter().collect::<Vec<_>>(),
                "arm": arm_name(map.arm()),
                "shoulder": shoulder.name(),
            })
        }
        None => json!({
            "cell": null, "directions": [], "indices": [],
            "arm": arm_name(map.arm()), "shoulder": shoulder.name(),
        }),
    };
    println!("{v}");
    Ok(())
}

/// Colour of a cell holding `n` directions: green (few), blue, red (many), as in Fig. 4.
fn count_colour(n: usize, max: usize) -> [u8; 3] {
    if n == 0 {
        return [245, 245, 245];
    }
    let t = n as f32 / max.max(1) as f32;
    let shade = |base: [u8; 3], s: f32| base.map(|c| (c as f32 * (0.55 + 0.45 * s)) as u8);
    if t < 1.0 / 3.0 {
        shade([40, 200, 60], t * 3.0)
    } else if t < 2.0 / 3.0 {
        shade([40, 80, 230], t * 3.0 - 1.0)
    } else {
        shade([230, 40, 40], t * 3.0 - 2.0)
    }
}

/// The posture colours of the union panels.
const POSTURE_COLOURS: [[u8; 3]; 4] = [[220, 40, 40], [40, 80, 230], [40, 180, 60], [240, 150, 30]];

fn plot(a: &PlotArgs) -> CmdResult {
    let bytes = read_map(&a.map)?;
    let map = ReachMap::<{ usize::MAX }>::parse(&bytes).map_err(|e| cli_err!("{e}"))?;
    let g = *map.geometry();
    let [nx, ny, nz] = g.cells.map(|c| c as usize);
    let max = (0..g.cell_count())
        .map(|c| map.cell_linear(c).len())
        .max()
        .unwrap_or(0);

    // Left: eight horizontal slices (x up the panel = forward, y to the left = left), every
    // `nz / 8` cells from the bottom, each cell coloured by its number of directions.
    let px = (192 / nx.max(ny)).max(2);
    let (pw, ph) = (ny * px, nx * px);
    let gap = 8;
    let mut slices = Rgb {
        width: 4 * pw + 3 * gap,
        height: 2 * ph + gap,
        data: vec![255; (4 * pw + 3 * gap) * (2 * ph + gap) * 3],
    };
    let mut slice_heights = Vec::new();
    for s in 0..8 {
        let k = (s * nz + nz / 2) / 8;
        slice_heights.push(g.origin.z + (k as f32 + 0.5) * g.cell_size);
        let (x0, y0) = ((s % 4) * (pw + gap), (s / 4) * (ph + gap));
        for i in 0..nx {
            for j in 0..ny {
                let n = map
                    .cell(grab_core::reach::CellIndex {
                        i: i as u32,
                        j: j as u32,
                        k: k as u32,
                    })
                    .len();
                let c = count_colour(n, max);
                // Forward (x) up, left (+y) to the left of the panel.
                let (cx, cy) = (x0 + (ny - 1 - j) * px, y0 + (nx - 1 - i) * px);
                for dy in 0..px {
                    for dx in 0..px {
                        slices.put((cx + dx) as i64, (cy + dy) as i64, c);
                    }
                }
            }
        }
        // The shoulder (origin of the map).
        let sx = x0 as f32 + (ny as f32 - (-g.origin.y / g.cell_size)) * px as f32;
        let sy = y0 as f32 + (nx as f32 - (-g.origin.x / g.cell_size)) * px as f32;
        slices.dot(sx, sy, 1, [0, 0, 0]);
    }

    // Right: side (x–z at the shoulder's y) and front (y–z at x = 0.10) views in the standing
    // torso frame, coloured by the first posture that reaches the point: stand, sit, lean-left,
    // lean-right.
    let arm = map.arm();
    let shoulder = shoulder_in_torso(arm);
    let size = 360usize;
    let span = 0.6f32;
    let union_panel = |side: bool| {
        let mut img = Rgb {
            width: size,
            height: size,
            data: vec![255; size * size * 3],
        };
        let mut counts = [0usize; 4];
        for r in 0..size {
            for c in 0..size {
                let h = shoulder.z + span / 2.0 - (r as f32 + 0.5) / size as f32 * span;
                let a = (c as f32 + 0.5) / size as f32 * span - span / 2.0;
                let p = if side {
                    Vec3::new(shoulder.x + a + 0.1, shoulder.y, h)
                } else {
                    // Looking at the robot: its left (+y) on the right of the picture.
                    Vec3::new(0.10, shoulder.y + a, h)
                };
                for (n, pos) in ShoulderPosition::ALL.iter().enumerate() {
                    if let Some((_, set)) = map.directions_at(p, *pos) {
                        if !set.is_empty() {
                            img.put(c as i64, r as i64, POSTURE_COLOURS[n]);
                            counts[n] += 1;
                            break;
                        }
                    }
                }
            }
        }
        let to_px = |a: f32, h: f32| {
            (
                (a + span / 2.0) / span * size as f32,
                (shoulder.z + span / 2.0 - h) / span * size as f32,
            )
        };
        let (sx, sy) = if side {
            to_px(-0.1, shoulder.z)
        } else {
            to_px(0.0, shoulder.z)
        };
        img.dot(sx, sy, 2, [0, 0, 0]);
        (img, counts)
    };
    let (side, side_counts) = union_panel(true);
    let (front, front_counts) = union_panel(false);
    let right = Rgb::side_by_side(&side, &front, gap);
    let mut picture = Rgb::side_by_side(&slices, &right, 3 * gap);
    // Frame the picture's height to the taller half (side_by_side pads with white).
    picture.height = picture.height.max(1);
    picture.write_png(&a.out)?;
    let v = json!({
        "out": a.out.display().to_string(),
        "arm": arm_name(arm),
        "max_directions_per_cell": max,
        "left": {
            "what": "8 horizontal slices of the map (forward up, robot's left to the left), cells coloured by how many directions they hold: green few, blue more, red most; black dot: shoulder",
            "slice_z_in_shoulder_frame_m": slice_heights,
        },
        "right": {
            "what": "union over shoulder positions in the standing torso frame, side view (x-z through the shoulder) and front view (y-z at x=0.10 m); colour = first posture that reaches: red stand, blue sit, green lean-left, orange lean-right",
            "span_m": span,
            "side_pixels_per_posture": side_counts,
            "front_pixels_per_posture": front_counts,
        },
    });
    println!("{v}");
    Ok(())
}
