//! Detector stages on rendered VGA scenes where the mug is fully visible: the image work of a
//! frame (half-resolution images and CNS of both levels, both cameras), a whole global search in
//! one frame (paper: ≈320 ms on its Atom; target ≤ 10 ms here), and one tracking frame
//! (refinement from the last pose; paper: 1.8 ms; target ≤ 0.1 ms).

use glam::Vec3;
use grab_core::detect::decision::judge;
use grab_core::detect::global::{GlobalSearch, SearchProgress};
use grab_core::detect::local::refine;
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::Shape;
use grab_core::geometry::Pose;
use grab_core::model::blob::Model;
use grab_hal_mock::render::RandomScene;

use super::{time, Bench};
use crate::cmd::detect::CnsLevels;
use crate::formats::image::GrayBuf;

/// Fully visible scenes, each its pair and the true pose.
fn scenes(n: usize) -> Vec<(RandomScene, GrayBuf, GrayBuf, Pose)> {
    let mesh = grab_hal_mock::mug::mug();
    let mut out = Vec::new();
    let mut seed = 500u64;
    while out.len() < n {
        seed += 1;
        let s = RandomScene::generate(seed, &mesh, Vec3::Z, true);
        let v = s.object_visibility().expect("a positive scene");
        if !(v.in_view && v.left >= 0.95 && v.right >= 0.95) {
            continue;
        }
        let (w, h) = (s.rig.left.width as usize, s.rig.left.height as usize);
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        s.render(0, &mut l, &mut r);
        let truth = s.model_in_left().expect("a positive scene");
        out.push((
            s,
            GrayBuf {
                data: l,
                width: w,
                height: h,
            },
            GrayBuf {
                data: r,
                width: w,
                height: h,
            },
            truth,
        ));
    }
    out
}

/// The mean over `scenes` of each scene's fastest of `runs` calls of `f(scene)`, µs: on a shared
/// machine the fastest run is the one least disturbed, so this compares builds more steadily
/// than the median.
fn mean_of_fastest(scenes: usize, runs: usize, mut f: impl FnMut(usize)) -> f64 {
    let mut sum = 0.0;
    for j in 0..scenes {
        let mut best = f64::MAX;
        for _ in 0..runs {
            let t = std::time::Instant::now();
            f(j);
            best = best.min(t.elapsed().as_secs_f64() * 1e6);
        }
        sum += best;
    }
    sum / scenes.max(1) as f64
}

/// This thread's CPU time so far, ns (`None` where there is none). Unlike the wall clock it does
/// not run while another process has the core, so on a shared machine it compares builds more
/// fairly.
fn thread_cpu_ns() -> Option<u64> {
    #[cfg(unix)]
    {
        use nix::time::{clock_gettime, ClockId};
        let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).ok()?;
        Some(t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// [`mean_of_fastest`] in thread CPU time, µs (`None` without [`thread_cpu_ns`]).
fn mean_of_fastest_cpu(scenes: usize, runs: usize, mut f: impl FnMut(usize)) -> Option<f64> {
    let mut sum = 0.0;
    for j in 0..scenes {
        let mut best = u64::MAX;
        for _ in 0..runs {
            let t = thread_cpu_ns()?;
            f(j);
            best = best.min(thread_cpu_ns()?.saturating_sub(t));
        }
        sum += best as f64 / 1e3;
    }
    Some(sum / scenes.max(1) as f64)
}

/// Register the detector stages.
pub fn register(b: &mut Bench) {
    let names = [
        "detect_cns_both_levels_stereo",
        "detect_global_search_vga",
        "detect_track_frame",
    ];
    if !names.iter().any(|n| b.wants(n)) {
        return;
    }
    let blob = crate::cmd::model::builtin_mug_model().expect("the mug builds");
    let model = Model::from_bytes(&blob).expect("valid blob");
    let set = scenes(4);
    let params = DetectorParams::default();
    if b.wants(names[0]) {
        let (_, l, r, _) = &set[0];
        let t = time(b.budget_ms, || {
            std::hint::black_box(CnsLevels::compute(l, r).expect("VGA"));
        });
        b.push_us(names[0], t).extra(
            "what",
            "half images + CNS at full and half resolution, both cameras",
        );
    }
    let levels: Vec<CnsLevels> = set
        .iter()
        .map(|(_, l, r, _)| CnsLevels::compute(l, r).expect("VGA"))
        .collect();
    // One scorer per scene, made before timing (on the robot it lives across frames).
    let mut scorers: Vec<_> = set
        .iter()
        .zip(&levels)
        .map(|((s, _, _, _), lv)| lv.scorer(&model, s.rig).expect("scorer"))
        .collect();
    if b.wants(names[1]) {
        let mut i = 0;
        let mut blocks = 0u64;
        let mut runs = 0u64;
        let t = time(b.budget_ms.max(3000), || {
            let scorer = &mut scorers[i % set.len()];
            let mut search: Box<GlobalSearch<8>> = Box::new(GlobalSearch::new());
            if let SearchProgress::Finished(r) =
                search.step(scorer.as_mut(), &params.global, u32::MAX)
            {
                // With the decision and the turn check, as the detector finishes a search.
                let j = judge(
                    scorer.as_mut(),
                    r,
                    &params.global.full_refine,
                    &params.decision,
                );
                blocks += j.refined.blocks as u64;
            }
            runs += 1;
            i += 1;
        });
        // Less noisy on a shared machine: each scene's fastest of a few runs.
        // One whole search with its judgement, timed on the wall and in thread CPU time.
        let mut search_scene = |j: usize| {
            let mut search: Box<GlobalSearch<8>> = Box::new(GlobalSearch::new());
            if let SearchProgress::Finished(r) =
                search.step(scorers[j].as_mut(), &params.global, u32::MAX)
            {
                std::hint::black_box(judge(
                    scorers[j].as_mut(),
                    r,
                    &params.global.full_refine,
                    &params.decision,
                ));
            }
        };
        let best = mean_of_fastest(set.len(), 7, &mut search_scene);
        let cpu = mean_of_fastest_cpu(set.len(), 7, &mut search_scene);
        b.push_us(names[1], t)
            .extra("mean_of_fastest_us", best)
            .extra("mean_of_fastest_thread_cpu_us", cpu.unwrap_or(f64::NAN))
            .extra("target_us", 10_000.0)
            .extra("paper_atom_us", 320_000.0)
            .extra("blocks_per_search", blocks as f64 / runs.max(1) as f64)
            .extra("scenes", set.len());
    }
    if b.wants(names[2]) {
        // Contour points and rasterizations of one tracking frame (diagnostics).
        let mut points = 0usize;
        let mut rasters = 0u32;
        for (j, (_, _, _, truth)) in set.iter().enumerate() {
            let s = scorers[j].as_mut();
            if let Some((l, r)) = s.contours(Shape::Full, truth) {
                points += l.len() + r.len();
            }
            let before = s.rasterizations();
            let start = Pose::new(
                truth.rotation,
                truth.translation + Vec3::new(0.003, -0.002, 0.002),
            );
            refine(s, Shape::Full, &start, &params.track);
            rasters += s.rasterizations() - before;
        }
        let mut i = 0;
        let t = time(b.budget_ms, || {
            let (_, _, _, truth) = &set[i % set.len()];
            let scorer = &mut scorers[i % set.len()];
            // Tracking from last frame's pose, 3 mm off.
            let start = Pose::new(
                truth.rotation,
                truth.translation + Vec3::new(0.003, -0.002, 0.002),
            );
            std::hint::black_box(refine(scorer.as_mut(), Shape::Full, &start, &params.track));
            i += 1;
        });
        // One tracking frame of scene `j`, from last frame's pose 3 mm off.
        let mut track_frame = |j: usize| {
            let (_, _, _, truth) = &set[j];
            let start = Pose::new(
                truth.rotation,
                truth.translation + Vec3::new(0.003, -0.002, 0.002),
            );
            std::hint::black_box(refine(
                scorers[j].as_mut(),
                Shape::Full,
                &start,
                &params.track,
            ));
        };
        let best = mean_of_fastest(set.len(), 300, &mut track_frame);
        let cpu = mean_of_fastest_cpu(set.len(), 300, &mut track_frame);
        b.push_us(names[2], t)
            .extra("mean_of_fastest_us", best)
            .extra("mean_of_fastest_thread_cpu_us", cpu.unwrap_or(f64::NAN))
            .extra("target_us", 100.0)
            .extra("paper_atom_us", 1800.0)
            .extra("passes", params.track.passes)
            .extra("stereo_rasterizations", rasters as f64 / set.len() as f64)
            .extra(
                "contour_points_both_cameras",
                points as f64 / set.len() as f64,
            );
    }
}
