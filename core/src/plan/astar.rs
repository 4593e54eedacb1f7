//! The bounded, allocation-free A* planner through the cells of the reachability map (paper IV.D).
//!
//! **Graph.** Nodes are the map's cells (26-connected). Each cell gets one lower-arm direction
//! `d(x)`: the cell's reachable direction nearest to a reference that blends the grasp direction
//! into the hand's current direction by progress along the way (so `d(x)` depends on the cell
//! only, which keeps the search a proper graph search). A cell is usable only if it has such a
//! direction and the open hand's fingers placed at the cell centre with that direction collide
//! with no obstacle; an edge is usable only if its two directions differ by at most
//! [`PlannerParams::max_turn`].
//!
//! **Costs.** Edge cost (9): `f_c0·|x_k − x_{k−1}| + f_c1·|d(x_k) − d(x_{k−1})|`; heuristic (6):
//! `f_h0·|x − x_goal| + f_h1·|d(x) − d(x_goal)|` (chord lengths of unit directions). With
//! `f_h0 ≤ f_c0` and `f_h1 ≤ f_c1` the heuristic is consistent (triangle inequality), and the answer
//! is optimal unless the bounded open list had to drop a node that could have been better.
//!
//! **Direction of search.** As in the paper, from the selected grasp (start) to the current hand
//! cell (goal); the waypoints come out in the order the hand moves: hand first, grasp last.
//!
//! **Lazy evaluation.** Evaluating a cell (direction lookup, finger check) is most of the work, so
//! a neighbour is first queued with a lower bound of its key and evaluated only if that entry
//! comes up (then it is queued again with its true key). The keys stay lower bounds, so the
//! answer is that of A* on the fully evaluated graph (the tests compare it with Dijkstra and with
//! the `pathfinding` crate's A*), with a fraction of the cells evaluated.

use glam::Vec3;
use heapless::Vec;

use super::collision::{finger_hits, Cylinder, NearAxis, Segment};
use super::open_list::{OpenList, Pushed};
use super::spline::Waypoint;

/// Index of a cell: `x + nx·(y + ny·z)`.
pub type CellId = u32;

/// The id of `cell` in `space` (`x + nx·(y + ny·z)`).
pub fn cell_id<S: CellSpace>(space: &S, cell: [u32; 3]) -> CellId {
    let [nx, ny, _] = space.dims();
    cell[0] + nx * (cell[1] + ny * cell[2])
}

/// The cell space the planner searches: the reachability map seen from one shoulder position.
pub trait CellSpace {
    /// Cells along x, y, z.
    fn dims(&self) -> [u32; 3];
    /// Centre of a cell in the planning frame (torso frame).
    fn center(&self, cell: [u32; 3]) -> Vec3;
    /// The cell containing a point, if inside the space.
    fn cell_of(&self, p: Vec3) -> Option<[u32; 3]>;
    /// The reachable lower-arm direction of `cell` nearest to `wanted` (unit), if any lies within
    /// `max_angle` radians of it.
    fn nearest_direction(&self, cell: [u32; 3], wanted: Vec3, max_angle: f32) -> Option<Vec3>;

    /// [`Self::nearest_direction`] with its answer's index (the space's own numbering of its
    /// directions, `u32::MAX` if it has none) and a `hint`: the index of an earlier answer that is
    /// probably near (the planner passes the direction of the cell it expands). The answer is that
    /// of [`Self::nearest_direction`]; a good hint only finds it faster. The default ignores the
    /// hint.
    fn nearest_direction_hinted(
        &self,
        cell: [u32; 3],
        wanted: Vec3,
        max_angle: f32,
        hint: u32,
    ) -> Option<(Vec3, u32)> {
        let _ = hint;
        self.nearest_direction(cell, wanted, max_angle)
            .map(|d| (d, u32::MAX))
    }

    /// [`Self::nearest_direction_hinted`] with the angle limit prepared once by the caller (its
    /// cosine): the same answer. The default asks [`Self::nearest_direction_hinted`].
    fn nearest_direction_limited(
        &self,
        cell: [u32; 3],
        wanted: Vec3,
        limit: &AngleLimit,
        hint: u32,
    ) -> Option<(Vec3, u32)> {
        self.nearest_direction_hinted(cell, wanted, limit.angle(), hint)
    }

    /// `Some((origin, axes))` if the space is a regular grid: the centre of cell `(i, j, k)` is
    /// `origin + i·axes[0] + j·axes[1] + k·axes[2]` (up to rounding), which the planner then
    /// computes itself instead of asking [`Self::center`]. The default, `None`, makes it ask.
    fn grid(&self) -> Option<(Vec3, [Vec3; 3])> {
        None
    }
}

/// A largest angle between two unit directions with its cosine, computed once for many tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleLimit {
    angle: f32,
    cos: f32,
}

impl AngleLimit {
    /// The limit `angle` (radians; its cosine is taken of it clamped to `0..=π`).
    pub fn new(angle: f32) -> Self {
        AngleLimit {
            angle,
            cos: libm::cosf(angle.clamp(0.0, core::f32::consts::PI)),
        }
    }

    /// The angle, as given.
    pub fn angle(&self) -> f32 {
        self.angle
    }

    /// `cos(angle)` of the angle clamped to `0..=π` (NaN for a NaN angle).
    pub fn cos(&self) -> f32 {
        self.cos
    }
}

/// The open hand's finger segments in the hand frame (after WristYaw, origin at the wrist), from
/// the URDF's finger chains ([`crate::kinematics::arm::fingers_in_hand`] at opening 1): each
/// finger's three phalanges are collinear when open, so one segment each; the thumb's two
/// phalanges meet at a 1.5 mm kink, so two.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandModel {
    /// Finger segments in the hand frame.
    pub fingers: [Segment; 4],
    /// Radius of a finger, m.
    pub finger_radius: f32,
    /// The reachability map's reference point in the hand frame: on the lower-arm axis,
    /// 57.75 mm past the wrist (the planner's positions are reference points).
    pub reference_in_wrist: Vec3,
}

impl HandModel {
    /// The NAO's open hand.
    pub fn nao_open() -> Self {
        let p = crate::kinematics::arm::fingers_in_hand(1.0);
        HandModel {
            fingers: [
                Segment {
                    a: p[0].a,
                    b: p[2].b,
                },
                Segment {
                    a: p[3].a,
                    b: p[5].b,
                },
                p[6],
                p[7],
            ],
            finger_radius: 0.007,
            reference_in_wrist: Vec3::new(crate::kinematics::arm::HAND_OFFSET_X, 0.0, 0.0),
        }
    }

    /// The hand frame's axes for a lower-arm direction `dir` and a wanted hand "up"
    /// ([`crate::kinematics::arm::hand_axes`]): returns (x, y, z).
    pub fn wrist_axes(dir: Vec3, up: Vec3) -> (Vec3, Vec3, Vec3) {
        crate::kinematics::arm::hand_axes(dir, up)
    }

    /// A sphere around every finger in the wrist frame: (centre, radius including the finger
    /// radius). An obstacle farther than that from the centre touches no finger.
    pub fn bounds(&self) -> (Vec3, f32) {
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for f in &self.fingers {
            lo = lo.min(f.a).min(f.b);
            hi = hi.max(f.a).max(f.b);
        }
        let c = (lo + hi) * 0.5;
        let r = self
            .fingers
            .iter()
            .map(|f| (f.a - c).length().max((f.b - c).length()))
            .fold(0.0, f32::max);
        (c, r + self.finger_radius)
    }

    /// The distance from the reference point beyond which no part of a finger lies (finger
    /// radius included), whatever the hand's orientation.
    pub fn reach_from_reference(&self) -> f32 {
        let (c, r) = self.bounds();
        (c - self.reference_in_wrist).length() + r
    }

    /// Whether the fingers, placed by `to_torso` (a point of the wrist frame to the torso frame),
    /// touch an obstacle: a bounding-sphere test per obstacle first, the finger segments only for
    /// obstacles near the hand.
    fn fingers_hit(&self, to_torso: impl Fn(Vec3) -> Vec3, obstacles: &[Cylinder]) -> bool {
        self.fingers_hit_within(self.bounds(), to_torso, obstacles)
    }

    /// [`Self::fingers_hit`] with the bounding sphere ([`Self::bounds`]) given.
    fn fingers_hit_within(
        &self,
        (c, r): (Vec3, f32),
        to_torso: impl Fn(Vec3) -> Vec3,
        obstacles: &[Cylinder],
    ) -> bool {
        let centre = to_torso(c);
        let mut segs: Option<[Segment; 4]> = None;
        for o in obstacles {
            let point = Segment {
                a: centre,
                b: centre,
            };
            let (d2, _, _) = super::collision::segment_distance_sq(&point, &o.axis);
            let reach = r + o.radius;
            // NaN fails this test and falls through to the exact (NaN-safe) check.
            if d2 > reach * reach {
                continue;
            }
            let segs = segs.get_or_insert_with(|| {
                self.fingers.map(|f| Segment {
                    a: to_torso(f.a),
                    b: to_torso(f.b),
                })
            });
            if segs.iter().any(|s| finger_hits(s, self.finger_radius, o)) {
                return true;
            }
        }
        false
    }

    /// Whether the hand whose frame (after WristYaw, origin at the wrist, as forward kinematics
    /// gives it: `torso_from_hand`) is `hand` touches an obstacle.
    pub fn collides_at(&self, hand: &crate::geometry::Pose, obstacles: &[Cylinder]) -> bool {
        self.fingers_hit(|p| hand.transform_point(p), obstacles)
    }

    /// [`Self::collides_within`] with the bounding-sphere test of each obstacle prepared
    /// (`near[i]` for `obstacles[i]`, reaching the sphere's radius plus the obstacle's; the
    /// sphere's centre in the wrist frame is `centre`): the same finger segments and tests for
    /// the obstacles near the hand.
    #[cfg(test)]
    fn collides_near(
        &self,
        centre: Vec3,
        reference: Vec3,
        dir: Vec3,
        up: Vec3,
        obstacles: &[Cylinder],
        near: &[NearAxis],
    ) -> bool {
        self.collides_turned(&self.turned(centre, dir, up), reference, obstacles, near)
    }

    /// The wrist-frame points the finger check places, turned into the torso frame for a
    /// lower-arm direction `dir` (not yet moved to a reference point): they depend on the direction
    /// only, so the planner reuses them for every cell with the same direction.
    fn turned(&self, centre: Vec3, dir: Vec3, up: Vec3) -> TurnedHand {
        let (x, y, z) = Self::wrist_axes(dir, up);
        let to_torso = |p: Vec3| x * p.x + y * p.y + z * p.z;
        TurnedHand {
            reference: to_torso(self.reference_in_wrist),
            centre: to_torso(centre),
            fingers: self.fingers.map(|f| [to_torso(f.a), to_torso(f.b)]),
        }
    }

    /// [`Self::collides_within`] with the bounding-sphere test of each obstacle prepared
    /// (`near[i]` for `obstacles[i]`, reaching the sphere's radius plus the obstacle's) and the
    /// hand turned for its direction ([`Self::turned`]): the same finger segments and tests for
    /// the obstacles near the hand.
    fn collides_turned(
        &self,
        turned: &TurnedHand,
        reference: Vec3,
        obstacles: &[Cylinder],
        near: &[NearAxis],
    ) -> bool {
        let origin = reference - turned.reference;
        let centre = origin + turned.centre;
        let mut segs: Option<[Segment; 4]> = None;
        for (o, t) in obstacles.iter().zip(near) {
            if !t.is_near(centre) {
                continue;
            }
            let segs = segs.get_or_insert_with(|| {
                turned.fingers.map(|[a, b]| Segment {
                    a: origin + a,
                    b: origin + b,
                })
            });
            if segs.iter().any(|s| finger_hits(s, self.finger_radius, o)) {
                return true;
            }
        }
        false
    }

    /// Whether the hand with its reference point at `reference` and lower-arm direction `dir`
    /// touches an obstacle (the wrist turned so that its z axis is as close to `up` as the forearm
    /// allows).
    pub fn collides(&self, reference: Vec3, dir: Vec3, up: Vec3, obstacles: &[Cylinder]) -> bool {
        self.collides_within(self.bounds(), reference, dir, up, obstacles)
    }

    /// [`Self::collides`] with the bounding sphere ([`Self::bounds`]) computed once by the caller.
    fn collides_within(
        &self,
        bounds: (Vec3, f32),
        reference: Vec3,
        dir: Vec3,
        up: Vec3,
        obstacles: &[Cylinder],
    ) -> bool {
        let (x, y, z) = Self::wrist_axes(dir, up);
        let to_torso = |p: Vec3| x * p.x + y * p.y + z * p.z;
        let origin = reference - to_torso(self.reference_in_wrist);
        self.fingers_hit_within(bounds, |p| origin + to_torso(p), obstacles)
    }
}

/// The open hand's points for one lower-arm direction, turned into the torso frame but not yet
/// moved to a reference point: the reference point, the bounding sphere's centre and the finger
/// segments' ends (see `HandModel::collides_turned`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct TurnedHand {
    reference: Vec3,
    centre: Vec3,
    fingers: [[Vec3; 2]; 4],
}

/// Turned hands ([`TurnedHand`]) of one plan by direction, in a few direct-mapped slots: cells
/// of a path mostly share a handful of directions, and turning the hand (the wrist axes, two
/// roots and divisions, and eight rotations) is most of a finger check near an obstacle.
struct TurnedHands {
    /// The direction's bits (the key) and its turned hand.
    slots: [Option<([u32; 3], TurnedHand)>; Self::SLOTS],
}

impl TurnedHands {
    const SLOTS: usize = 16;

    fn new() -> Self {
        TurnedHands {
            slots: [None; Self::SLOTS],
        }
    }

    /// The hand turned for `dir`, made by `turn` unless this plan already made it for the same
    /// direction, bit for bit.
    fn get(&mut self, dir: Vec3, turn: impl FnOnce() -> TurnedHand) -> TurnedHand {
        let key = dir.to_array().map(f32::to_bits);
        let hash = key[0] ^ key[1].rotate_left(11) ^ key[2].rotate_left(22);
        let slot = &mut self.slots[(hash ^ (hash >> 16)) as usize % Self::SLOTS];
        match slot {
            Some((k, t)) if *k == key => *t,
            _ => {
                let t = turn();
                *slot = Some((key, t));
                t
            }
        }
    }
}

/// The four factors of the paper's Table I and the search limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerParams {
    /// `f_c0`: weight of distance in the cost.
    pub f_c0: f32,
    /// `f_c1`: weight of direction change in the cost.
    pub f_c1: f32,
    /// `f_h0`: weight of distance in the heuristic.
    pub f_h0: f32,
    /// `f_h1`: weight of direction difference in the heuristic.
    pub f_h1: f32,
    /// Largest change of lower-arm direction between neighbouring waypoints, rad.
    pub max_turn: f32,
    /// Largest angle between a cell's direction and its reference, rad.
    pub max_deviation: f32,
    /// Node expansions before giving up.
    pub max_expansions: u32,
    /// The hand's wanted "up" (wrist z axis), torso frame.
    pub hand_up: Vec3,
}

impl PlannerParams {
    /// Table I, row 1: admissible, prefers homogeneous directions (`1, 0.5, 1, 0.5`).
    pub const TABLE_I_1: (f32, f32, f32, f32) = (1.0, 0.5, 1.0, 0.5);
    /// Table I, row 2: admissible, distances only (`1, 0, 1, 0`).
    pub const TABLE_I_2: (f32, f32, f32, f32) = (1.0, 0.0, 1.0, 0.0);
    /// Table I, row 3: greedy, distance and direction (`0, 0, 1, 1`).
    pub const TABLE_I_3: (f32, f32, f32, f32) = (0.0, 0.0, 1.0, 1.0);
    /// Table I, row 4: greedy, distance only (`0, 0, 1, 0`).
    pub const TABLE_I_4: (f32, f32, f32, f32) = (0.0, 0.0, 1.0, 0.0);

    /// Parameters with the given factors and default limits.
    pub fn with_factors((f_c0, f_c1, f_h0, f_h1): (f32, f32, f32, f32)) -> Self {
        PlannerParams {
            f_c0,
            f_c1,
            f_h0,
            f_h1,
            ..Self::default()
        }
    }

    /// Whether the heuristic never overestimates (then a found path is optimal unless nodes were dropped).
    pub fn is_admissible(&self) -> bool {
        self.f_h0 <= self.f_c0 && self.f_h1 <= self.f_c1
    }
}

impl Default for PlannerParams {
    /// Table I row 1, 25° per step, 40° deviation, 20 000 expansions, hand up = torso z.
    fn default() -> Self {
        PlannerParams {
            f_c0: 1.0,
            f_c1: 0.5,
            f_h0: 1.0,
            f_h1: 0.5,
            max_turn: 25f32.to_radians(),
            max_deviation: 40f32.to_radians(),
            max_expansions: 20_000,
            hand_up: Vec3::Z,
        }
    }
}

/// Why planning could not start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanError {
    /// The cell space has more cells than the storage holds.
    StorageTooSmall {
        /// Cells in the space.
        cells: u32,
        /// Cells the storage holds.
        capacity: u32,
    },
    /// The start (grasp) lies outside the cell space.
    StartOutside,
    /// The goal (hand) lies outside the cell space.
    GoalOutside,
    /// A position or direction is NaN or infinite, or a direction is zero.
    NotFinite,
}

/// How a search ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanStatus {
    /// A path was found; `optimal` says whether it is provably optimal for the parameters.
    Found {
        /// Provably optimal (admissible parameters, and no dropped node could have been better).
        optimal: bool,
    },
    /// No path: `proven` when the whole reachable graph was searched, otherwise the budget or the
    /// open list's capacity ran out.
    NoPath {
        /// The graph holds no path.
        proven: bool,
    },
}

/// The result of [`Planner::plan`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanReport {
    /// How it ended.
    pub status: PlanStatus,
    /// Path cost (9) (0 if no path).
    pub cost: f32,
    /// Nodes expanded.
    pub expanded: u32,
    /// Cells whose direction was looked up (their finger check is made when they come up).
    pub evaluated: u32,
    /// Nodes dropped because the open list was full.
    pub dropped: u32,
}

/// A bitset over `64·W` cells.
#[derive(Clone, Debug)]
pub struct BitSet<const W: usize> {
    words: [u64; W],
}

impl<const W: usize> BitSet<W> {
    /// All clear.
    pub const fn new() -> Self {
        BitSet { words: [0; W] }
    }
    /// Clear all.
    pub fn clear(&mut self) {
        self.words = [0; W];
    }
    /// Bit `i` (false beyond the capacity).
    pub fn get(&self, i: u32) -> bool {
        let (w, b) = ((i / 64) as usize, i % 64);
        w < W && self.words[w] & (1 << b) != 0
    }
    /// Set bit `i` (ignored beyond the capacity).
    pub fn set(&mut self, i: u32) {
        let (w, b) = ((i / 64) as usize, i % 64);
        if w < W {
            self.words[w] |= 1 << b;
        }
    }
    /// Clear bit `i` (ignored beyond the capacity).
    pub fn unset(&mut self, i: u32) {
        let (w, b) = ((i / 64) as usize, i % 64);
        if w < W {
            self.words[w] &= !(1 << b);
        }
    }
    /// Bits held.
    pub const fn capacity() -> u32 {
        (W * 64) as u32
    }
}

impl<const W: usize> Default for BitSet<W> {
    fn default() -> Self {
        Self::new()
    }
}

const NO_PARENT: u32 = u32::MAX;

/// The planner's per-cell state, one byte a cell: one load answers every question the search
/// asks about a neighbour (the bits are cleared per plan for the space's cells only).
#[derive(Clone, Debug)]
struct CellFlags<const C: usize>([u8; C]);

impl<const C: usize> CellFlags<C> {
    /// Expanded.
    const CLOSED: u8 = 1;
    /// Has a lower bound or a cost in `g` from this search.
    const TOUCHED: u8 = 2;
    /// Its direction was looked up.
    const EVALUATED: u8 = 4;
    /// Its finger check was made.
    const CHECKED: u8 = 8;
    /// Has a direction and (if checked) the fingers touch nothing.
    const USABLE: u8 = 16;

    fn clear(&mut self, cells: usize) {
        let n = cells.min(C);
        self.0[..n].fill(0);
    }
    fn get(&self, i: u32, f: u8) -> bool {
        self.0.get(i as usize).is_some_and(|b| b & f != 0)
    }
    fn set(&mut self, i: u32, f: u8) {
        if let Some(b) = self.0.get_mut(i as usize) {
            *b |= f;
        }
    }
    fn unset(&mut self, i: u32, f: u8) {
        if let Some(b) = self.0.get_mut(i as usize) {
            *b &= !f;
        }
    }
}

/// Obstacles the planner's per-cell prune covers (with more, every finger check is made in full).
const MAX_PRUNED_OBSTACLES: usize = 16;

/// The lower-arm direction a cell gets in the plan of `request`, or `None` if the cell is not
/// usable: no reachable direction near its reference (the grasp direction blended into the hand's
/// by progress), or the open hand there touches an obstacle. Depends on the cell only.
pub fn usable_direction<S: CellSpace>(
    space: &S,
    request: &PlanRequest<'_>,
    cell: [u32; 3],
) -> Option<Vec3> {
    let ends = Ends::new(space, request)?;
    ends.usable(space, request, cell)
}

/// What [`usable_direction`] needs of the two ends, computed once per search.
#[derive(Clone, Copy, Debug)]
struct Ends {
    x_start: Vec3,
    x_goal: Vec3,
    d_start: Vec3,
    d_goal: Vec3,
}

impl Ends {
    fn new<S: CellSpace>(space: &S, request: &PlanRequest<'_>) -> Option<Ends> {
        Some(Ends {
            x_start: space.center(space.cell_of(request.grasp.reference)?),
            x_goal: space.center(space.cell_of(request.hand.reference)?),
            d_start: request.grasp.dir.normalize_or(Vec3::X),
            d_goal: request.hand.dir.normalize_or(Vec3::X),
        })
    }

    /// The cell's direction, before the finger check.
    fn direction<S: CellSpace>(
        &self,
        space: &S,
        request: &PlanRequest<'_>,
        cell: [u32; 3],
    ) -> Option<Vec3> {
        let reference = self.reference(space.center(cell));
        space.nearest_direction(cell, reference, request.params.max_deviation)
    }

    /// The reference direction of a cell centred at `x`: the grasp direction blended into the
    /// hand's by progress.
    fn reference(&self, x: Vec3) -> Vec3 {
        let (a, b) = ((x - self.x_start).length(), (x - self.x_goal).length());
        let lambda = if a + b > 0.0 { a / (a + b) } else { 0.0 };
        (self.d_start * (1.0 - lambda) + self.d_goal * lambda).normalize_or(self.d_start)
    }

    /// Whether the open hand at the cell's centre with direction `d` touches an obstacle.
    fn collides<S: CellSpace>(
        space: &S,
        request: &PlanRequest<'_>,
        cell: [u32; 3],
        d: Vec3,
    ) -> bool {
        request.hand_model.collides(
            space.center(cell),
            d,
            request.params.hand_up,
            request.obstacles,
        )
    }

    fn usable<S: CellSpace>(
        &self,
        space: &S,
        request: &PlanRequest<'_>,
        cell: [u32; 3],
    ) -> Option<Vec3> {
        let d = self.direction(space, request, cell)?;
        (!Self::collides(space, request, cell, d)).then_some(d)
    }
}

/// An open-list entry, 4 bytes: a cell, the top bit saying whether the entry is exact. An exact
/// entry's key is the cell's `g + h` when pushed (one above the cell's current `g + h` is a stale
/// duplicate); a lazy entry's key is a lower bound for a cell not evaluated yet, which is
/// evaluated when the entry comes up.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry {
    cell_and_flag: u32,
}

impl Entry {
    const EXACT: u32 = 1 << 31;
    /// Cell ids must stay below this.
    const CELL_MASK: u32 = Self::EXACT - 1;

    fn exact(cell: u32) -> Self {
        Entry {
            cell_and_flag: cell | Self::EXACT,
        }
    }

    fn lazy(cell: u32) -> Self {
        Entry {
            cell_and_flag: cell,
        }
    }

    fn cell(self) -> u32 {
        self.cell_and_flag & Self::CELL_MASK
    }

    fn is_exact(self) -> bool {
        self.cell_and_flag & Self::EXACT != 0
    }
}

/// A cell's coordinates from its id (`x + nx·(y + ny·z)`) without a division per call: the
/// quotients by `nx` and `ny` as a multiplication by a reciprocal scaled by 2³², which is exact for
/// every id when `ids · max(nx, ny) < 2³²` (for `i = q·d + r`, `⌊i·m/2³²⌋` with
/// `m = ⌊2³²/d⌋ + 1` is `q + ⌊r/d + i·e/(d·2³²)⌋` with `0 < e ≤ d`, and the sum stays below 1);
/// larger spaces divide.
#[derive(Clone, Copy, Debug)]
struct CellCoords {
    nx: u32,
    ny: u32,
    recip_nx: u64,
    recip_ny: u64,
    exact: bool,
}

impl CellCoords {
    fn new(nx: u32, ny: u32, cells: u32) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        CellCoords {
            nx,
            ny,
            recip_nx: (1u64 << 32) / nx as u64 + 1,
            recip_ny: (1u64 << 32) / ny as u64 + 1,
            exact: (cells as u64) * (nx.max(ny) as u64) < 1 << 32,
        }
    }

    fn of(&self, i: u32) -> [u32; 3] {
        let (y_z, z) = if self.exact {
            let y_z = ((i as u64 * self.recip_nx) >> 32) as u32;
            (y_z, ((y_z as u64 * self.recip_ny) >> 32) as u32)
        } else {
            (i / self.nx, i / self.nx / self.ny)
        };
        [i - y_z * self.nx, y_z - z * self.ny, z]
    }
}

/// The set bits of a neighbour mask, lowest first.
#[derive(Clone, Copy, Debug)]
struct BitIter(u32);

impl Iterator for BitIter {
    type Item = usize;
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let k = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(k)
    }
}

/// `f·|a − b|`, without the square root when `f` is 0 (Table I's rows 2–4 weigh direction by 0):
/// the same value for finite directions, which the planner's are.
#[inline(always)]
fn weighted_chord(f: f32, a: Vec3, b: Vec3) -> f32 {
    if f == 0.0 {
        0.0
    } else {
        f * (a - b).length()
    }
}

/// The 26 neighbour offsets of a cell.
const NEIGHBOURS: [[i32; 3]; 26] = {
    let mut out = [[0; 3]; 26];
    let mut k = 0;
    let mut i = 0;
    while i < 27 {
        let o = [i % 3 - 1, (i / 3) % 3 - 1, i / 9 - 1];
        if o[0] != 0 || o[1] != 0 || o[2] != 0 {
            out[k] = o;
            k += 1;
        }
        i += 1;
    }
    out
};

/// What the planner keeps of a cell besides its flags, in one 32-byte record: a neighbour test
/// reads and writes several of these fields, which then share a cache line instead of taking a
/// line in each of six arrays (about 5 % faster on the Table I scenarios in the development
/// machine's slow state, the same in its quick one; see the README's Benchmarks).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct CellRecord {
    /// Cost from the start; while the cell is unevaluated, the best lower bound of its key.
    g: f32,
    /// The heuristic of a touched cell: its distance term until the cell is evaluated, the whole
    /// heuristic (6) after (computed once a cell instead of once per neighbour test).
    h: f32,
    parent: u32,
    /// Of a touched, unevaluated cell: bit `k` is set when its neighbour at `NEIGHBOURS[k]` was
    /// expanded (the parents its evaluation relaxes from, without testing all 26).
    expanded_near: u32,
    dir: Vec3,
    /// The space's index of `dir` (a hint for the neighbours' lookups), `u32::MAX` if unknown.
    dir_index: u32,
}

impl CellRecord {
    const EMPTY: CellRecord = CellRecord {
        g: f32::INFINITY,
        h: 0.0,
        parent: NO_PARENT,
        expanded_near: 0,
        dir: Vec3::ZERO,
        dir_index: u32::MAX,
    };
}

const _: () = assert!(core::mem::size_of::<CellRecord>() == 32);

/// The planner with its caller-provided fixed storage: up to `C` cells (`W = ⌈C/64⌉` words of
/// bitset) and an open list of `OPEN` entries. It is large (33 bytes per cell and 8 per open-list
/// entry: 510 KiB for the 13 824 cells of the arm's map): keep it in a `static` or a long-lived
/// struct, not on a small stack.
pub struct Planner<const C: usize, const W: usize, const OPEN: usize> {
    /// Per cell: expanded, touched, evaluated, checked, usable (see [`CellFlags`]).
    flags: CellFlags<C>,
    /// Per cell: cost, heuristic, parent, direction (see [`CellRecord`]).
    rec: [CellRecord; C],
    open: OpenList<Entry, OPEN>,
}

impl<const C: usize, const W: usize, const OPEN: usize> Default for Planner<C, W, OPEN> {
    fn default() -> Self {
        Self::new()
    }
}

/// One planning request.
#[derive(Clone, Copy, Debug)]
pub struct PlanRequest<'a> {
    /// The grasp: palm point and lower-arm direction (the search's start).
    pub grasp: Waypoint,
    /// The hand now (the search's goal).
    pub hand: Waypoint,
    /// Cylinders the fingers must not touch.
    pub obstacles: &'a [Cylinder],
    /// The hand model.
    pub hand_model: &'a HandModel,
    /// Factors and limits.
    pub params: &'a PlannerParams,
}

impl<const C: usize, const W: usize, const OPEN: usize> Planner<C, W, OPEN> {
    /// Empty storage.
    pub fn new() -> Self {
        Planner {
            flags: CellFlags([0; C]),
            rec: [CellRecord::EMPTY; C],
            open: OpenList::new(),
        }
    }

    /// Plan from `request.grasp` to `request.hand` through `space`; the waypoints (hand first,
    /// grasp last) go into `path`. If `path` is too short for the found path, the report says Found
    /// but `path` holds only the first `P` waypoints — size it for the space's diameter.
    ///
    /// ```
    /// use grab_core::plan::astar::{CellSpace, HandModel, PlanRequest, PlanStatus, Planner, PlannerParams};
    /// use grab_core::plan::spline::Waypoint;
    /// use glam::Vec3;
    /// /// An 8×8×8 grid of 20 mm cells where every cell offers every direction.
    /// struct Open;
    /// impl CellSpace for Open {
    ///     fn dims(&self) -> [u32; 3] { [8, 8, 8] }
    ///     fn center(&self, c: [u32; 3]) -> Vec3 { (Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) + 0.5) * 0.02 }
    ///     fn cell_of(&self, p: Vec3) -> Option<[u32; 3]> {
    ///         let q = p / 0.02;
    ///         (q.min_element() >= 0.0 && q.max_element() < 8.0).then(|| [q.x as u32, q.y as u32, q.z as u32])
    ///     }
    ///     fn nearest_direction(&self, _: [u32; 3], wanted: Vec3, _: f32) -> Option<Vec3> { Some(wanted) }
    /// }
    /// let params = PlannerParams::default();
    /// let hand = HandModel::nao_open();
    /// let req = PlanRequest {
    ///     grasp: Waypoint { reference: Open.center([0, 0, 0]), dir: Vec3::X },
    ///     hand: Waypoint { reference: Open.center([5, 0, 0]), dir: Vec3::X },
    ///     obstacles: &[], hand_model: &hand, params: &params,
    /// };
    /// let mut planner = Box::new(Planner::<512, 8, 256>::new());
    /// let mut path = heapless::Vec::<Waypoint, 32>::new();
    /// let report = planner.plan(&Open, &req, &mut path).unwrap();
    /// assert_eq!(report.status, PlanStatus::Found { optimal: true });
    /// assert_eq!(path.len(), 6); // hand first, grasp last, one waypoint per cell
    /// assert!((report.cost - 0.1).abs() < 1e-5);
    /// ```
    pub fn plan<S: CellSpace, const P: usize>(
        &mut self,
        space: &S,
        request: &PlanRequest<'_>,
        path: &mut Vec<Waypoint, P>,
    ) -> Result<PlanReport, PlanError> {
        self.plan_avoiding(space, request, None, path)
    }

    /// Limit the open list to `n` entries (at most `OPEN`, at least 1): a smaller budget than the
    /// storage, chosen at run time. Kept until changed.
    pub fn set_open_limit(&mut self, n: usize) {
        self.open.set_limit(n);
    }

    /// The open list's entry limit.
    pub fn open_limit(&self) -> usize {
        self.open.limit()
    }

    /// Whether the last search evaluated cell `id` (looked up its direction and checked the fingers).
    pub fn was_evaluated(&self, id: CellId) -> bool {
        self.flags.get(id, CellFlags::<C>::EVALUATED)
    }

    /// Whether the last search found cell `id` usable (only meaningful if it was evaluated): it
    /// has a direction and, if its finger check was made ([`Self::was_checked`]), the fingers
    /// touch nothing.
    pub fn was_usable(&self, id: CellId) -> bool {
        self.flags.get(id, CellFlags::<C>::USABLE)
    }

    /// Whether the last search made the finger check of cell `id` (checks wait until a cell comes
    /// up in the open list).
    pub fn was_checked(&self, id: CellId) -> bool {
        self.flags.get(id, CellFlags::<C>::CHECKED)
    }

    /// Whether the last search expanded cell `id`.
    pub fn was_expanded(&self, id: CellId) -> bool {
        self.flags.get(id, CellFlags::<C>::CLOSED)
    }

    /// The direction the last search gave cell `id` (meaningful if it was usable).
    pub fn direction_of(&self, id: CellId) -> Vec3 {
        self.rec.get(id as usize).map_or(Vec3::ZERO, |r| r.dir)
    }

    /// [`Planner::plan`], treating the cells set in `blocked` (ids as in [`cell_id`]) as unusable —
    /// for example cells whose waypoint turned out not to be realisable. The two ends are never
    /// blocked.
    pub fn plan_avoiding<S: CellSpace, const P: usize>(
        &mut self,
        space: &S,
        request: &PlanRequest<'_>,
        blocked: Option<&BitSet<W>>,
        path: &mut Vec<Waypoint, P>,
    ) -> Result<PlanReport, PlanError> {
        path.clear();
        let [nx, ny, nz] = space.dims();
        let cells = nx.saturating_mul(ny).saturating_mul(nz);
        let capacity = (C as u32)
            .min(BitSet::<W>::capacity())
            .min(Entry::CELL_MASK);
        if cells > capacity || nx == 0 || ny == 0 || nz == 0 {
            return Err(PlanError::StorageTooSmall { cells, capacity });
        }
        let g_ok = |w: &Waypoint| {
            w.reference.is_finite() && w.dir.is_finite() && w.dir.length_squared() > 1e-12
        };
        if !g_ok(&request.grasp) || !g_ok(&request.hand) {
            return Err(PlanError::NotFinite);
        }
        let p = request.params;
        let start_c = space
            .cell_of(request.grasp.reference)
            .ok_or(PlanError::StartOutside)?;
        let goal_c = space
            .cell_of(request.hand.reference)
            .ok_or(PlanError::GoalOutside)?;
        let id = |c: [u32; 3]| c[0] + nx * (c[1] + ny * c[2]);
        let coords = CellCoords::new(nx, ny, cells);
        let (start, goal) = (id(start_c), id(goal_c));
        let (d_start, d_goal) = (request.grasp.dir.normalize(), request.hand.dir.normalize());

        self.flags.clear(cells as usize);
        self.open.clear();
        // `g` and `parent` of a cell are (re)set when it is first touched in this search: no
        // clearing of the whole arrays per plan.
        let mut report = PlanReport {
            status: PlanStatus::NoPath { proven: false },
            cost: 0.0,
            expanded: 0,
            evaluated: 0,
            dropped: 0,
        };
        // The two ends are where the hand is and where the grasp is: usable by definition.
        for (c, d) in [(start, d_start), (goal, d_goal)] {
            self.rec[c as usize].dir_index = u32::MAX;
            self.flags.set(c, CellFlags::<C>::TOUCHED);
            self.flags.set(c, CellFlags::<C>::EVALUATED);
            self.flags.set(c, CellFlags::<C>::CHECKED);
            self.flags.set(c, CellFlags::<C>::USABLE);
            self.rec[c as usize].dir = d;
            self.rec[c as usize].g = f32::INFINITY;
            self.rec[c as usize].parent = NO_PARENT;
        }
        let ends = Ends::new(space, request).ok_or(PlanError::StartOutside)?;
        // The start's direction is the grasp's, not one of the space's: the start cell's direction
        // nearest to it stands in as the hint for its neighbours' lookups (only a hint).
        self.rec[start as usize].dir_index = space
            .nearest_direction_hinted(start_c, d_start, core::f32::consts::PI, u32::MAX)
            .map_or(u32::MAX, |(_, i)| i);
        // Cell centres from the grid's axes when the space is a regular grid (cheaper than a
        // transform per cell).
        let grid = space.grid();
        // (A macro so that it is inlined everywhere; a closure was not.)
        macro_rules! centre {
            ($c:expr) => {{
                let c: [u32; 3] = $c;
                match &grid {
                    Some((o, a)) => {
                        *o + a[0] * c[0] as f32 + a[1] * c[1] as f32 + a[2] * c[2] as f32
                    }
                    None => space.center(c),
                }
            }};
        }
        let deviation = AngleLimit::new(p.max_deviation);
        // The direction lookup of a cell, hinted with a neighbour's direction (see
        // `CellSpace::nearest_direction_hinted`).
        let lookup = |c: [u32; 3], hint: u32| {
            // The reference from the space's own centre, exactly as `usable_direction` makes it.
            space.nearest_direction_limited(c, ends.reference(space.center(c)), &deviation, hint)
        };
        // The finger check's bounding sphere, once per plan instead of once per cell.
        let hand_bounds = request.hand_model.bounds();
        // A per-plan prune: the hand at a cell whose centre is farther from every obstacle's axis
        // than the hand reaches from its palm (plus a margin for rounding) touches nothing, so
        // most cells need one point-to-axis distance per obstacle and no hand frame. The prune
        // only skips checks the full one would pass (it is conservative).
        let reach = request.hand_model.reach_from_reference() + 1e-4;
        let mut near_tests = Vec::<NearAxis, MAX_PRUNED_OBSTACLES>::new();
        for o in request.obstacles.iter().take(MAX_PRUNED_OBSTACLES) {
            let _ = near_tests.push(NearAxis::new(o, reach + o.radius));
        }
        let all_pruned = request.obstacles.len() <= MAX_PRUNED_OBSTACLES;
        // The finger check's per-obstacle bounding-sphere test as a prepared point-to-axis test
        // (cheaper than a segment-to-segment distance), with the same margin: an obstacle it
        // passes cannot touch a finger, so the answer is that of the full check.
        let mut sphere_tests = Vec::<NearAxis, MAX_PRUNED_OBSTACLES>::new();
        for o in request.obstacles.iter().take(MAX_PRUNED_OBSTACLES) {
            let _ = sphere_tests.push(NearAxis::new(o, hand_bounds.1 + 1e-4 + o.radius));
        }
        // The finger check with the hand turned once per direction.
        let mut turned_hands = TurnedHands::new();
        let mut collides = |c: [u32; 3], d: Vec3| {
            let x = centre!(c);
            if !all_pruned {
                return request.hand_model.collides_within(
                    hand_bounds,
                    x,
                    d,
                    p.hand_up,
                    request.obstacles,
                );
            }
            if !near_tests.iter().any(|t| t.is_near(x)) {
                return false;
            }
            let hand = request.hand_model;
            let turned = turned_hands.get(d, || hand.turned(hand_bounds.0, d, p.hand_up));
            hand.collides_turned(&turned, x, request.obstacles, &sphere_tests)
        };
        // When the heuristic weighs direction more than the cost does (greedy sets), the lower
        // bound of a neighbour's key before its direction is known is loose (see `dir_lower`), so a
        // neighbour's direction is looked up when it is generated and only its finger check waits
        // until it comes up; otherwise its direction lookup waits too (see below).
        let eager_direction = p.f_h1 > p.f_c1;
        let x_goal = centre!(goal_c);
        let x_start = centre!(start_c);
        // The heuristic (6) in two terms: a cell's distance term is kept in `h` from its first
        // touch, the direction term is added when its direction is known (the same sum as
        // `h_dist(x) + h_dir(d)` at once).
        let h_dist = |x: Vec3| p.f_h0 * (x - x_goal).length();
        let h_dir = |d: Vec3| weighted_chord(p.f_h1, d, d_goal);
        self.rec[start as usize].h = h_dist(x_start) + h_dir(d_start);
        self.rec[goal as usize].h = h_dist(x_goal) + h_dir(d_goal);
        // Before a neighbour's direction is known, its key is bounded below using the expanded
        // cell's direction: an edge turns the lower arm by a chord t ≤ T (the turn limit), which
        // costs f_c1·t and lowers the heuristic's direction term by at most f_h1·t (triangle
        // inequality), so the direction part of the key is at least the minimum over t ∈ [0, T].
        let turn_chord = 2.0 * libm::sinf(0.5 * p.max_turn.clamp(0.0, core::f32::consts::PI));
        let dir_lower = |a: f32| {
            if p.f_c1 >= p.f_h1 {
                p.f_h1 * a
            } else {
                let t = a.min(turn_chord);
                p.f_c1 * t + p.f_h1 * (a - t)
            }
        };
        let cos_turn = libm::cosf(p.max_turn);
        let offset = |c: [u32; 3], o: &[i32; 3]| {
            [c[0] as i32 + o[0], c[1] as i32 + o[1], c[2] as i32 + o[2]]
        };
        // The edge cost (9) of the step from cell `a` by neighbour offset `k` (`b = a + offset`;
        // the reverse step has the same cost). On a grid, the distance of a step to neighbour `k`
        // is the same from every cell: then the cells' centres are not needed.
        let step_len: Option<[f32; 26]> = grid.map(|(_, a)| {
            NEIGHBOURS
                .map(|o| (a[0] * o[0] as f32 + a[1] * o[1] as f32 + a[2] * o[2] as f32).length())
        });
        // (Off the grid: the centres' distance; a closure the hot path calls only then.)
        let off_grid_step = |k: usize, a: [u32; 3]| {
            let b = offset(a, &NEIGHBOURS[k]).map(|v| v as u32);
            (centre!(b) - centre!(a)).length()
        };
        // (A macro, not a closure: the compiler did not inline the closure into the hot loops.)
        macro_rules! step_edge {
            ($k:expr, $a:expr, $d_a:expr, $d_b:expr) => {{
                let l = match &step_len {
                    Some(l) => l[$k],
                    None => off_grid_step($k, $a),
                };
                p.f_c0 * l + weighted_chord(p.f_c1, $d_b, $d_a)
            }};
        }
        // The edge cost with no direction change (the lazy bounds' cost part), per offset.
        let flat_step: Option<[f32; 26]> =
            step_len.map(|l| l.map(|l| p.f_c0 * l + p.f_c1 * Vec3::ZERO.length()));
        // Neighbour ids as offsets of the cell's id, and whether a cell's neighbours all lie in
        // the space (most do): then no bounds test per neighbour.
        let delta: [u32; 26] =
            NEIGHBOURS.map(|o| (o[0] + nx as i32 * (o[1] + ny as i32 * o[2])) as u32);
        let is_inner = |c: [u32; 3]| {
            c[0].wrapping_sub(1) < nx.saturating_sub(2)
                && c[1].wrapping_sub(1) < ny.saturating_sub(2)
                && c[2].wrapping_sub(1) < nz.saturating_sub(2)
        };
        let in_space = |n: [i32; 3]| {
            n[0] >= 0
                && n[1] >= 0
                && n[2] >= 0
                && n[0] < nx as i32
                && n[1] < ny as i32
                && n[2] < nz as i32
        };
        self.rec[start as usize].g = 0.0;
        let push =
            |open: &mut OpenList<Entry, OPEN>, key: f32, e: Entry, r: &mut PlanReport| match open
                .push(key, e)
            {
                Pushed::Stored => {}
                Pushed::Evicted(..) | Pushed::Rejected => r.dropped += 1,
            };
        push(
            &mut self.open,
            self.rec[start as usize].h,
            Entry::exact(start),
            &mut report,
        );
        // Lazy evaluation: a neighbour not evaluated yet is pushed with a lower bound of its key
        // (see `dir_lower`), once per improvement of that bound (the bound is kept in `g` until
        // the cell is evaluated). When such an entry comes up, the cell's direction is looked up
        // and its true cost is taken over every expanded neighbour (each of which had pushed such
        // an entry and marked itself in `expanded_near`), and it is pushed again with its true
        // key. Keys stay lower bounds of the true ones, so the search order and the answer are
        // those of A* on the fully evaluated graph, with far fewer cells evaluated (most
        // neighbours never come up).
        // An entry that would come up next anyway (its key is not above the list's smallest)
        // skips the list: an evaluated cell's exact entry often does.
        let mut pending: Option<(f32, Entry)> = None;
        loop {
            let (key, e) = match pending.take() {
                Some(p) => p,
                None => match self.open.pop() {
                    Some(p) => p,
                    None => break,
                },
            };
            let cell = e.cell();
            if self.flags.get(cell, CellFlags::<C>::CLOSED) {
                continue;
            }
            let c = coords.of(cell);
            if !e.is_exact() {
                if self.flags.get(cell, CellFlags::<C>::EVALUATED) {
                    continue; // relaxed from every expanded neighbour when it was evaluated
                }
                self.flags.set(cell, CellFlags::<C>::EVALUATED);
                self.rec[cell as usize].g = f32::INFINITY;
                self.rec[cell as usize].parent = NO_PARENT;
                report.evaluated += 1;
                if blocked.is_some_and(|b| b.get(cell)) {
                    continue; // never usable: leave the bit clear
                }
                // The expanded neighbours (each pushed a lazy entry for this cell), in offset
                // order.
                let near = self.rec.get(cell as usize).map_or(0, |r| r.expanded_near);
                let parents = BitIter(near);
                let hint = parents
                    .map(|k| self.rec[cell.wrapping_add(delta[k]) as usize].dir_index)
                    .find(|&i| i != u32::MAX)
                    .unwrap_or(u32::MAX);
                let Some((d_n, d_index)) = lookup(c, hint) else {
                    continue;
                };
                self.flags.set(cell, CellFlags::<C>::USABLE);
                self.rec[cell as usize].dir = d_n;
                self.rec[cell as usize].dir_index = d_index;
                let (mut best, mut best_parent) = (f32::INFINITY, NO_PARENT);
                for k in parents {
                    let qi = cell.wrapping_add(delta[k]);
                    let d_q = self.rec[qi as usize].dir;
                    if d_n.dot(d_q) < cos_turn {
                        continue;
                    }
                    // The step from q to this cell is the reverse of offset k: the same cost.
                    let g_new = self.rec[qi as usize].g + step_edge!(k, c, d_q, d_n);
                    if g_new < best {
                        (best, best_parent) = (g_new, qi);
                    }
                }
                let h_n = self.rec[cell as usize].h + h_dir(d_n);
                self.rec[cell as usize].h = h_n;
                if best < f32::INFINITY {
                    self.rec[cell as usize].g = best;
                    self.rec[cell as usize].parent = best_parent;
                    let key = best + h_n;
                    if self.open.peek_key().is_none_or(|top| key <= top) {
                        pending = Some((key, Entry::exact(cell)));
                    } else {
                        push(&mut self.open, key, Entry::exact(cell), &mut report);
                    }
                }
                continue;
            }
            // The cell's key now: its `g` only falls, so a larger key is from a stale duplicate
            // (the exact keys were pushed as this same sum).
            if key > self.rec[cell as usize].g + self.rec[cell as usize].h {
                continue; // a stale duplicate
            }
            if !self.flags.get(cell, CellFlags::<C>::CHECKED) {
                // The finger check, deferred until the cell comes up.
                self.flags.set(cell, CellFlags::<C>::CHECKED);
                if collides(c, self.rec[cell as usize].dir) {
                    self.flags.unset(cell, CellFlags::<C>::USABLE);
                    continue;
                }
            } else if !self.flags.get(cell, CellFlags::<C>::USABLE) {
                continue; // its check failed when an earlier entry came up
            }
            if cell == goal {
                report.cost = self.rec[cell as usize].g;
                let optimal =
                    p.is_admissible() && self.open.best_dropped().is_none_or(|k| report.cost <= k);
                report.status = PlanStatus::Found { optimal };
                self.write_path(space, request, goal, start, |i| coords.of(i), path);
                return Ok(report);
            }
            if report.expanded >= p.max_expansions {
                return Ok(report);
            }
            self.flags.set(cell, CellFlags::<C>::CLOSED);
            report.expanded += 1;
            let d_c = self.rec[cell as usize].dir;
            let hint = self.rec[cell as usize].dir_index;
            let g_c = self.rec[cell as usize].g;
            let key_dir_lower = dir_lower((d_c - d_goal).length());
            let inner = is_inner(c);
            if eager_direction {
                // Every neighbour not evaluated yet is evaluated now, before any is relaxed (each
                // cell's evaluation depends on that cell and the hint only, so the order does not
                // matter). Their reference directions are computed together first: each is a
                // chain of square roots and divisions, and in one loop without branches the
                // chains overlap instead of waiting behind the lookups' branches.
                let mut todo = [(0u32, [0u32; 3]); 26];
                let mut n_todo = 0;
                for (k, off) in NEIGHBOURS.iter().enumerate() {
                    let ni = cell.wrapping_add(delta[k]);
                    if !inner && !in_space(offset(c, off)) {
                        continue;
                    }
                    let Some(&state) = self.flags.0.get(ni as usize) else {
                        continue;
                    };
                    if state & (CellFlags::<C>::CLOSED | CellFlags::<C>::EVALUATED) != 0 {
                        continue;
                    }
                    self.flags.set(ni, CellFlags::<C>::TOUCHED);
                    self.flags.set(ni, CellFlags::<C>::EVALUATED);
                    self.rec[ni as usize].g = f32::INFINITY;
                    self.rec[ni as usize].parent = NO_PARENT;
                    report.evaluated += 1;
                    if blocked.is_some_and(|b| b.get(ni)) {
                        continue; // never usable
                    }
                    todo[n_todo] = (ni, offset(c, off).map(|v| v as u32));
                    n_todo += 1;
                }
                let todo = &todo[..n_todo];
                let mut wanted = [Vec3::ZERO; 26];
                for (w, &(_, nc)) in wanted.iter_mut().zip(todo) {
                    // The reference from the space's own centre, as `usable_direction` makes it.
                    *w = ends.reference(space.center(nc));
                }
                for (&w, &(ni, nc)) in wanted.iter().zip(todo) {
                    if let Some((d, i)) = space.nearest_direction_limited(nc, w, &deviation, hint) {
                        self.flags.set(ni, CellFlags::<C>::USABLE);
                        self.rec[ni as usize].dir = d;
                        self.rec[ni as usize].dir_index = i;
                        self.rec[ni as usize].h = h_dist(centre!(nc)) + h_dir(d);
                    }
                }
            }
            for (k, off) in NEIGHBOURS.iter().enumerate() {
                let ni = cell.wrapping_add(delta[k]);
                if !inner && !in_space(offset(c, off)) {
                    continue;
                }
                let Some(&state) = self.flags.0.get(ni as usize) else {
                    continue;
                };
                if state & CellFlags::<C>::CLOSED != 0 {
                    continue;
                }
                if state & CellFlags::<C>::EVALUATED == 0 {
                    // A lazy bound (with eager directions every neighbour was evaluated above).
                    let nc = offset(c, off).map(|v| v as u32);
                    // This cell is the neighbour's parent at the reverse offset.
                    let me = 1u32 << (NEIGHBOURS.len() - 1 - k);
                    let touched = state & CellFlags::<C>::TOUCHED != 0;
                    if touched {
                        self.rec[ni as usize].expanded_near |= me;
                    } else {
                        self.flags.set(ni, CellFlags::<C>::TOUCHED);
                        self.rec[ni as usize].expanded_near = me;
                        self.rec[ni as usize].h = h_dist(centre!(nc));
                    }
                    let flat = match &flat_step {
                        Some(f) => f[k],
                        None => {
                            p.f_c0 * (centre!(nc) - centre!(c)).length()
                                + p.f_c1 * Vec3::ZERO.length()
                        }
                    };
                    let key = g_c + flat + self.rec[ni as usize].h + key_dir_lower;
                    // The bound is kept in `g` while the cell is unevaluated: push only when it
                    // improves.
                    if !touched || key < self.rec[ni as usize].g {
                        self.rec[ni as usize].g = key;
                        push(&mut self.open, key, Entry::lazy(ni), &mut report);
                    }
                    continue;
                }
                if !self.flags.get(ni, CellFlags::<C>::USABLE) {
                    continue;
                }
                let d_n = self.rec[ni as usize].dir;
                if d_n.dot(d_c) < cos_turn {
                    continue;
                }
                let g_new = g_c + step_edge!(k, c, d_c, d_n);
                if g_new < self.rec[ni as usize].g {
                    self.rec[ni as usize].g = g_new;
                    self.rec[ni as usize].parent = cell;
                    push(
                        &mut self.open,
                        g_new + self.rec[ni as usize].h,
                        Entry::exact(ni),
                        &mut report,
                    );
                }
            }
        }
        report.status = PlanStatus::NoPath {
            proven: report.dropped == 0,
        };
        Ok(report)
    }

    fn write_path<S: CellSpace, const P: usize>(
        &self,
        space: &S,
        request: &PlanRequest<'_>,
        goal: u32,
        start: u32,
        unid: impl Fn(u32) -> [u32; 3],
        path: &mut Vec<Waypoint, P>,
    ) {
        // Parents point from the goal (hand) back toward the start (grasp): that is the order of motion.
        let mut cell = goal;
        let mut guard = 0usize;
        loop {
            let reference = if cell == goal {
                request.hand.reference
            } else if cell == start {
                request.grasp.reference
            } else {
                space.center(unid(cell))
            };
            if path
                .push(Waypoint {
                    reference,
                    dir: self.rec[cell as usize].dir,
                })
                .is_err()
            {
                return;
            }
            if cell == start {
                return;
            }
            cell = self.rec[cell as usize].parent;
            guard += 1;
            if cell == NO_PARENT || guard > C {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn neighbour_offsets_are_symmetric() {
        // The lazy evaluation marks the expanded cell at the reverse offset `25 − k`.
        for k in 0..26 {
            assert_eq!(NEIGHBOURS[25 - k], NEIGHBOURS[k].map(|v| -v), "{k}");
        }
    }

    #[test]
    fn bit_iter_yields_set_bits_lowest_first() {
        let bits = (1u32 << 25) | (1 << 7) | (1 << 3) | 1;
        assert_eq!(BitIter(bits).collect::<std::vec::Vec<_>>(), [0, 3, 7, 25]);
        assert_eq!(BitIter(0).next(), None);
    }

    #[test]
    fn cell_coords_match_division() {
        // The reciprocals for small spaces (every id), the fallback for a large one.
        for [nx, ny, nz] in [
            [24u32, 24, 24],
            [1, 1, 1],
            [7, 3, 11],
            [1, 40, 2],
            [255, 1, 9],
        ] {
            let cells = nx * ny * nz;
            let coords = CellCoords::new(nx, ny, cells);
            assert!(coords.exact);
            for i in 0..cells {
                assert_eq!(coords.of(i), [i % nx, (i / nx) % ny, i / (nx * ny)], "{i}");
            }
        }
        let (nx, ny) = (70_000u32, 30_000u32);
        let coords = CellCoords::new(nx, ny, u32::MAX);
        assert!(!coords.exact);
        for i in [0, 69_999, 70_000, 2_099_999_999, u32::MAX] {
            assert_eq!(coords.of(i), [i % nx, (i / nx) % ny, i / (nx * ny)], "{i}");
        }
    }

    #[test]
    fn collides_near_agrees_with_collides_on_a_sweep_with_hits_and_misses() {
        let hand = HandModel::nao_open();
        let obstacles = [Cylinder::upright(Vec3::new(0.1, 0.0, -0.1), 0.2, 0.03)];
        let bounds = hand.bounds();
        let near = [NearAxis::new(
            &obstacles[0],
            bounds.1 + 1e-4 + obstacles[0].radius,
        )];
        let (mut hits, mut misses) = (0, 0);
        for i in 0..4000u32 {
            let t = i as f32 * 0.37;
            let reference = Vec3::new(
                0.1 * t.sin(),
                0.15 * (1.3 * t).cos(),
                0.05 * (0.7 * t).sin(),
            );
            let dir = Vec3::new((2.1 * t).cos(), (1.7 * t).sin(), 0.5 * (0.3 * t).cos());
            let got = hand.collides_near(bounds.0, reference, dir, Vec3::Z, &obstacles, &near);
            assert_eq!(
                got,
                hand.collides(reference, dir, Vec3::Z, &obstacles),
                "{i}"
            );
            if got {
                hits += 1;
            } else {
                misses += 1;
            }
        }
        assert!(hits > 200 && misses > 200, "{hits} {misses}");
    }

    #[test]
    fn turned_hands_give_the_turned_hand_of_the_asked_direction() {
        // Many directions over few slots: a slot holding another direction is turned anew.
        let hand = HandModel::nao_open();
        let centre = hand.bounds().0;
        let mut memo = TurnedHands::new();
        let dirs: std::vec::Vec<Vec3> = (0..200)
            .map(|i| {
                let t = (i % 50) as f32 * 0.7;
                Vec3::new(t.cos(), t.sin(), 0.3 * (1.9 * t).sin()).normalize()
            })
            .collect();
        let (mut made, mut asked) = (0, 0);
        for &d in &dirs {
            asked += 1;
            let got = memo.get(d, || {
                made += 1;
                hand.turned(centre, d, Vec3::Z)
            });
            // Equal up to rounding: on x87 (i586) the same expression may round differently
            // where it is inlined; another direction's hand would be centimetres off.
            let want = hand.turned(centre, d, Vec3::Z);
            let points = |t: &TurnedHand| {
                let f = t.fingers;
                [
                    t.reference,
                    t.centre,
                    f[0][0],
                    f[0][1],
                    f[1][0],
                    f[1][1],
                    f[2][0],
                    f[2][1],
                    f[3][0],
                    f[3][1],
                ]
            };
            for (a, b) in points(&got).iter().zip(points(&want)) {
                assert!(a.abs_diff_eq(b, 1e-6), "{a} vs {b}");
            }
        }
        // Each of the 50 directions is asked four times: some answers came from the memo.
        assert!(made < asked && made >= 50, "{made} of {asked}");
    }

    proptest! {
        /// The planner's finger check (bounding spheres as prepared point-to-axis tests) gives
        /// the full check's answer.
        #[test]
        fn collides_near_agrees_with_collides(
            reference in (-0.1f32..0.1, -0.1f32..0.1, -0.1f32..0.1),
            dir in (-1f32..1.0, -1f32..1.0, -1f32..1.0),
            up in (-1f32..1.0, -1f32..1.0, 0.2f32..1.0),
            radius in 0.005f32..0.05,
            tilt in -0.5f32..0.5,
        ) {
            let hand = HandModel::nao_open();
            let dir = Vec3::new(dir.0, dir.1, dir.2);
            prop_assume!(dir.length() > 0.1);
            let up = Vec3::new(up.0, up.1, up.2).normalize();
            let reference = Vec3::new(reference.0, reference.1, reference.2);
            let obstacles = [
                Cylinder {
                    axis: Segment { a: Vec3::new(0.0, 0.0, -0.1), b: Vec3::new(tilt, 0.0, 0.1) },
                    radius,
                },
                Cylinder::upright(Vec3::new(0.05, -0.04, -0.2), 0.3, 0.01),
            ];
            let bounds = hand.bounds();
            let near: std::vec::Vec<NearAxis> = obstacles
                .iter()
                .map(|o| NearAxis::new(o, bounds.1 + 1e-4 + o.radius))
                .collect();
            prop_assert_eq!(
                hand.collides_near(bounds.0, reference, dir, up, &obstacles, &near),
                hand.collides(reference, dir, up, &obstacles)
            );
        }
    }
}
