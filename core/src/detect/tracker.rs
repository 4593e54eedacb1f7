//! The detector's state machine: global search until a pose is accepted (its response above a
//! floor and its orientation contrast above the calibrated threshold, [`super::decision`]), then
//! tracking by local refinement each frame; back to search after the response stays below the
//! loss threshold (0.5) for 15 frames.

use super::decision::{judge, DecisionParams};
use super::global::{GlobalParams, GlobalSearch, SearchProgress};
use super::local::{refine, LocalParams};
use super::{Shape, StereoScorer};
use crate::geometry::Pose;

/// Settings of the detector.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectorParams {
    /// The global search.
    pub global: GlobalParams,
    /// Refinement per frame while tracking.
    pub track: LocalParams,
    /// A second refinement of a weak tracked frame (response below [`lost`](Self::lost)), from
    /// the same start; the better response wins. The default is the search's full refinement
    /// with a start scan and an upright restart: it recovers a pose that jumped (a knocked or
    /// pushed object, a frame that tracking misfitted) in one frame instead of searching again,
    /// and costs nothing while tracking goes well. `None`: weak frames are only counted.
    pub recover: Option<LocalParams>,
    /// Response a search result must reach to be accepted (with [`decision`](Self::decision)).
    pub accept: f32,
    /// The calibrated decision and the turn check of a search result.
    pub decision: DecisionParams,
    /// Response below which a tracked frame counts as weak.
    pub lost: f32,
    /// Weak frames in a row after which the object counts as lost.
    pub lost_frames: u32,
    /// Patches of the global search per frame (`u32::MAX`: the whole search in one frame).
    pub patches_per_frame: u32,
}

impl Default for DetectorParams {
    /// The paper's values: accept 0.65, lost below 0.5 for 15 frames, 2 patches per frame;
    /// weak frames refined again to recover (see [`recover`](Self::recover)).
    /// Tracking refines up to 2 passes (1 when the first moves the contour by less than 2 px)
    /// on contours thinned to 64 points per camera, without a final re-score: about 24 blocks
    /// a frame.
    fn default() -> Self {
        let global = GlobalParams::default();
        let recover = LocalParams {
            start_scan_blocks: 3,
            upright_restart: true,
            ..global.full_refine
        };
        DetectorParams {
            global,
            recover: Some(recover),
            track: LocalParams {
                passes: 2,
                converged_px: 2.0,
                final_score: false,
                max_points: 64,
                ..LocalParams::default()
            },
            accept: ACCEPT_RESPONSE,
            decision: DecisionParams::default(),
            lost: 0.5,
            lost_frames: 15,
            patches_per_frame: 2,
        }
    }
}

/// The default response floor of an accepted search result. The paper's 0.65 held only for our
/// renderer's look; the orientation contrast decides (see [`super::decision`]), this floor only
/// keeps out poses that barely touch an edge.
pub const ACCEPT_RESPONSE: f32 = 0.35;

/// The detector's mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// Scanning the image (`done` of `total` patches).
    Searching {
        /// Patches done.
        done: u32,
        /// Patches in all.
        total: u32,
    },
    /// Following the object.
    Tracking {
        /// Weak frames in a row.
        weak_frames: u32,
    },
}

/// One frame's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// The mode after this frame.
    pub mode: Mode,
    /// The object's pose in the left camera, when known this frame.
    pub pose: Option<Pose>,
    /// The response of that pose (0 without one).
    pub response: f32,
    /// Blocks scored this frame.
    pub blocks: u32,
    /// Whether the pose's turn about up is decided by the images (the handle seen): decided when
    /// the search accepted the object, kept while tracking.
    pub turn_known: bool,
}

/// Global search and tracking with `K` search candidates.
#[derive(Clone, Debug)]
pub struct Detector<const K: usize> {
    params: DetectorParams,
    search: GlobalSearch<K>,
    pose: Option<Pose>,
    weak: u32,
    turn_known: bool,
}

impl<const K: usize> Detector<K> {
    /// A detector that starts searching.
    pub fn new(params: DetectorParams) -> Self {
        Detector {
            params,
            search: GlobalSearch::new(),
            pose: None,
            weak: 0,
            turn_known: false,
        }
    }

    /// The settings.
    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// The pose being tracked (the last frame's), `None` while searching: this frame will refine
    /// from it.
    pub fn tracked_pose(&self) -> Option<Pose> {
        self.pose
    }

    /// Forget the object and search again.
    pub fn reset(&mut self) {
        self.search.reset();
        self.pose = None;
        self.weak = 0;
        self.turn_known = false;
    }

    /// Whether this frame only scans patches of the global search ([`GlobalSearch::scans_only`]):
    /// then it reads only the scan's level (half resolution when the scorer has it), and the
    /// caller may compute just that level's CNS images and call [`Detector::frame_scan`].
    pub fn scans_only(&self) -> bool {
        self.pose.is_none() && self.search.scans_only(self.params.patches_per_frame.max(1))
    }

    /// Process one stereo pair (through `scorer`).
    pub fn frame<S: StereoScorer>(&mut self, scorer: &mut S) -> Detection {
        self.frame_levels(scorer, true)
    }

    /// [`Detector::frame`] for a frame where only the scan's level was computed (as
    /// [`Detector::scans_only`] allows): the search scans and never finishes here. A frame
    /// that would track (which reads full resolution) does nothing: no pose, no blocks.
    pub fn frame_scan<S: StereoScorer>(&mut self, scorer: &mut S) -> Detection {
        self.frame_levels(scorer, false)
    }

    fn frame_levels<S: StereoScorer>(&mut self, scorer: &mut S, all_levels: bool) -> Detection {
        if let (Some(_), false) = (self.pose, all_levels) {
            return Detection {
                mode: Mode::Tracking {
                    weak_frames: self.weak,
                },
                pose: None,
                response: 0.0,
                blocks: 0,
                turn_known: self.turn_known,
            };
        }
        if let Some(pose) = self.pose {
            let mut r = refine(scorer, Shape::Full, &pose, &self.params.track);
            if let (true, Some(recover)) = (r.response < self.params.lost, &self.params.recover) {
                let again = refine(scorer, Shape::Full, &pose, recover);
                let blocks = r.blocks + again.blocks;
                if again.response > r.response {
                    r = again;
                }
                r.blocks = blocks;
            }
            if r.response < self.params.lost {
                self.weak += 1;
            } else {
                self.weak = 0;
            }
            if self.weak >= self.params.lost_frames {
                self.reset();
                return Detection {
                    mode: Mode::Searching { done: 0, total: 0 },
                    pose: None,
                    response: r.response,
                    blocks: r.blocks,
                    turn_known: false,
                };
            }
            self.pose = Some(r.pose);
            return Detection {
                mode: Mode::Tracking {
                    weak_frames: self.weak,
                },
                pose: Some(r.pose),
                response: r.response,
                blocks: r.blocks,
                turn_known: self.turn_known,
            };
        }
        let before = self.search.blocks();
        let per_frame = self.params.patches_per_frame.max(1);
        let progress = if all_levels {
            self.search.step(scorer, &self.params.global, per_frame)
        } else {
            self.search
                .step_scan(scorer, &self.params.global, per_frame)
        };
        match progress {
            SearchProgress::Scanning { done, total } => Detection {
                mode: Mode::Searching { done, total },
                pose: None,
                response: 0.0,
                blocks: self.search.blocks() - before,
                turn_known: false,
            },
            SearchProgress::Finished(r) => {
                let j = judge(
                    scorer,
                    r,
                    &self.params.global.full_refine,
                    &self.params.decision,
                );
                let r = j.refined;
                let blocks = r.blocks.saturating_sub(before);
                self.search.reset();
                if j.accepted(self.params.accept, &self.params.decision) {
                    self.pose = Some(r.pose);
                    self.weak = 0;
                    self.turn_known = j.turn.known;
                    Detection {
                        mode: Mode::Tracking { weak_frames: 0 },
                        pose: Some(r.pose),
                        response: r.response,
                        blocks,
                        turn_known: j.turn.known,
                    }
                } else {
                    Detection {
                        mode: Mode::Searching { done: 0, total: 0 },
                        pose: None,
                        response: r.response,
                        blocks,
                        turn_known: false,
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::local::tests::Bump;
    use crate::detect::pose_ops::rotation_angle_between;
    use glam::Vec3;

    #[test]
    fn a_weak_frame_recovers_a_pose_that_jumped_instead_of_searching() {
        let mut s = Bump::upright(Vec3::new(-0.02, 0.03, 0.27), 0.5);
        let truth = s.truth;
        let run = |recover: Option<LocalParams>, s: &mut Bump| {
            let params = DetectorParams {
                patches_per_frame: u32::MAX,
                recover,
                ..DetectorParams::default()
            };
            let mut d: Detector<4> = Detector::new(params);
            assert!(d.frame(s).pose.is_some());
            // The tracked pose is knocked: 25° of tilt and 15 mm off, as a pushed mug would be.
            let [_, t1, _] = super::super::pose_ops::object_axes(&truth, Vec3::Z);
            let knocked = super::super::pose_ops::rotate_about_origin(
                &Pose::new(
                    truth.rotation,
                    truth.translation + Vec3::new(0.015, 0.0, 0.0),
                ),
                t1,
                0.44,
            );
            d.pose = Some(knocked);
            let r = d.frame(s);
            (r, d.weak)
        };
        let (plain, weak) = run(None, &mut s);
        assert!(plain.response < 0.5 && weak == 1, "{plain:?}");
        let (recovered, weak) = run(DetectorParams::default().recover, &mut s);
        assert_eq!(weak, 0, "{recovered:?}");
        assert!(recovered.blocks > plain.blocks);
        let e = (recovered.pose.unwrap().translation - truth.translation).length();
        assert!(e < 0.003, "{e}");
    }

    #[test]
    fn search_finds_then_tracks_a_moving_object_and_loses_it() {
        let mut s = Bump::upright(Vec3::new(-0.04, 0.03, 0.27), 2.0);
        let truth = s.truth;
        let params = DetectorParams {
            patches_per_frame: 7,
            ..DetectorParams::default()
        };
        let mut d: Detector<4> = Detector::new(params);
        let mut frames = 0;
        let found = loop {
            frames += 1;
            let r = d.frame(&mut s);
            if let Some(p) = r.pose {
                break p;
            }
            assert!(frames < 40, "no detection after {frames} frames");
        };
        // 100 patches at 7 per frame.
        assert_eq!(frames, 15);
        assert!((found.translation - truth.translation).length() < 0.003);
        assert!(rotation_angle_between(&found.rotation, &truth.rotation) < 0.1);
        // Follow the object moving 3 mm per frame.
        for _ in 0..20 {
            s.truth.translation += Vec3::new(0.003, 0.0, 0.001);
            let r = d.frame(&mut s);
            assert!(matches!(r.mode, Mode::Tracking { weak_frames: 0 }));
            let e = (r.pose.unwrap().translation - s.truth.translation).length();
            assert!(e < 0.003, "{e}");
        }
        // The object vanishes: after 15 weak frames the detector searches again.
        s.truth.translation += Vec3::new(1.0, 0.0, 0.0);
        let mut weak = 0;
        loop {
            let r = d.frame(&mut s);
            if let Mode::Searching { .. } = r.mode {
                break;
            }
            weak += 1;
        }
        assert_eq!(weak, 14);
    }

    /// Frames that only scan, run as [`Detector::frame_scan`] where [`Detector::scans_only`]
    /// allows it, give the same detections as every frame run in full; the prediction holds
    /// for all but the first and the last frame of a search, and a scan-only frame never
    /// finishes (nor tracks).
    #[test]
    fn scan_only_frames_detect_as_full_frames() {
        let mut s = Bump::upright(Vec3::new(-0.04, 0.03, 0.27), 2.0);
        let params = DetectorParams {
            patches_per_frame: 7,
            ..DetectorParams::default()
        };
        let mut full: Detector<4> = Detector::new(params.clone());
        let mut split: Detector<4> = Detector::new(params);
        let mut scan_only = 0;
        for frame in 0..15 {
            let want = full.frame(&mut s);
            let got = if split.scans_only() {
                scan_only += 1;
                split.frame_scan(&mut s)
            } else {
                split.frame(&mut s)
            };
            assert_eq!(got, want, "frame {frame}");
        }
        // 100 patches at 7 a frame: the first (no patch count yet) and the last are full.
        assert_eq!(scan_only, 13);
        assert!(split.pose.is_some());
        // Tracking reads full resolution: a scan-only frame does nothing then.
        let r = split.frame_scan(&mut s);
        assert!(r.pose.is_none() && r.blocks == 0 && !split.scans_only());
        // With every patch scanned, a scan-only step waits for the next full one to finish.
        let mut search: GlobalSearch<4> = GlobalSearch::new();
        let global = DetectorParams::default().global;
        assert!(matches!(
            search.step_scan(&mut s, &global, u32::MAX),
            SearchProgress::Scanning {
                done: 100,
                total: 100
            }
        ));
        assert!(!search.scans_only(1));
        assert!(matches!(
            search.step(&mut s, &global, 1),
            SearchProgress::Finished(_)
        ));
    }
}
