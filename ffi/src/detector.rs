//! The detector alone: the CNS pyramid of a stereo pair, the global search with its refinement
//! (what `grab detect` runs), and tracking from a previous pose — for teams that keep their own
//! behaviour and only want the object's pose.

use core::ffi::c_void;
use core::ptr::addr_of_mut;

use grab_core::detect::decision::judge;
use grab_core::detect::global::{GlobalSearch, SearchProgress};
use grab_core::detect::local::refine;
use grab_core::detect::tracker::DetectorParams;
use grab_core::detect::Shape;
use grab_core::geometry::StereoRig;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{SCORER_POINTS, SCORER_VERTICES, SEARCH_CANDIDATES};
use grab_core::model::blob::Model;
use grab_core::vision::cns::CnsConfig;

use crate::status::*;
use crate::types::*;
use crate::util::{self, Arena};

/// A detector in caller storage (opaque; the handle is the storage's address).
pub struct GrabDetector {
    _opaque: [u8; 0],
}

/// What a search or a tracking step found.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrabDetection {
    /// Whether the detection holds: for a search, the detector's calibrated decision (response at
    /// least the floor 0.35 and balanced orientation contrast at least 0.5, as `grab detect`);
    /// for tracking, the response at least the loss threshold (0.5).
    pub found: bool,
    /// The stereo response of the pose (0..1; 0 without any).
    pub response: f32,
    /// The best pose, model frame in the left camera frame, whether or not it was found.
    pub model_in_left: GrabPose,
    /// Blocks of 8×8 shifts scored.
    pub blocks: u32,
    /// The search's balanced orientation contrast (the decision's score; 0 for tracking).
    pub contrast: f32,
    /// Whether the search decided the turn about up from the images (the handle seen); false
    /// for tracking.
    pub turn_known: bool,
}

#[repr(C)]
struct DetectorArena {
    magic: u64,
    model: Model<'static>,
    layout: CnsLayout,
    params: DetectorParams,
    cns: CnsConfig,
    has_pair: bool,
    search: GlobalSearch<SEARCH_CANDIDATES>,
}

impl Arena for DetectorArena {
    const MAGIC: u64 = u64::from_le_bytes(*b"GRABDET1");
}

/// Where the CNS buffer starts in the storage.
const BUFFER_OFFSET: usize = match util::round_up(core::mem::size_of::<DetectorArena>(), 64) {
    Some(n) => n,
    None => panic!("arena size"),
};

/// Alignment of a detector's storage.
const ALIGN: usize = core::mem::align_of::<DetectorArena>();

fn needed(width: u32, height: u32) -> Result<(CnsLayout, usize), GrabStatus> {
    let layout = CnsLayout::new(width as usize, height as usize).map_err(|_| GRAB_E_BAD_IMAGE)?;
    let total = BUFFER_OFFSET
        .checked_add(layout.buffer_len())
        .filter(|n| *n <= isize::MAX as usize)
        .ok_or(GRAB_E_BAD_IMAGE)?;
    Ok((layout, total))
}

/// Bytes of storage a detector for `width × height` images needs (both cameras, three
/// resolutions of CNS images, the search's state): written to `*size`.
///
/// Returns `GRAB_E_BAD_IMAGE` for images under 12×12 (or absurdly large), `GRAB_E_NULL` if
/// `size` is NULL.
///
/// # Safety
/// `size` must be NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn grab_detector_storage_size(
    width: u32,
    height: u32,
    size: *mut usize,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(size)?;
        let (_, n) = needed(width, height)?;
        // SAFETY: checked non-null; writable by the contract.
        unsafe { out.write(n) };
        Ok(())
    })())
}

/// The alignment a detector's storage needs (a power of two; `malloc` and `new` give at least
/// this on x86_64 and i686 — but check with `grab_detector_storage_align()`).
#[no_mangle]
pub extern "C" fn grab_detector_storage_align() -> usize {
    ALIGN
}

/// Build a detector for `width × height` stereo pairs in `storage` and write its handle to
/// `*detector`.
///
/// * `storage`: `storage_len` bytes, at least `grab_detector_storage_size(width, height)`,
///   aligned to `grab_detector_storage_align()`. The caller owns it; the detector lives in it
///   until the caller frees or reuses it (there is nothing to release: no heap, no handles).
///   It must not move while the detector is used.
/// * `model`, `model_len`: a model blob (`grab model build`), **borrowed, not copied**: the
///   caller keeps those bytes alive and unchanged for as long as the detector is used.
///
/// On an error nothing is written to `*detector` and the storage holds no detector.
///
/// # Safety
/// `storage` must be writable for `storage_len` bytes; `model` must be readable for `model_len`
/// bytes for the detector's whole life; `detector` must be writable.
#[no_mangle]
pub unsafe extern "C" fn grab_detector_init(
    storage: *mut c_void,
    storage_len: usize,
    model: *const u8,
    model_len: usize,
    width: u32,
    height: u32,
    detector: *mut *mut GrabDetector,
) -> GrabStatus {
    // SAFETY: the caller's contract, passed on.
    util::status(unsafe {
        init(
            storage,
            storage_len,
            model,
            model_len,
            width,
            height,
            detector,
        )
    })
}

unsafe fn init(
    storage: *mut c_void,
    storage_len: usize,
    model: *const u8,
    model_len: usize,
    width: u32,
    height: u32,
    detector: *mut *mut GrabDetector,
) -> Result<(), GrabStatus> {
    let out = util::out(detector)?;
    // SAFETY: readable for model_len bytes for the detector's life (the contract).
    let blob: &'static [u8] = unsafe { util::bytes(model, model_len)? };
    let (layout, total) = needed(width, height)?;
    let base = util::check_storage(storage, storage_len, total, ALIGN)?;
    let model = Model::from_bytes(blob).map_err(|_| GRAB_E_BAD_MODEL)?;
    let a = base.cast::<DetectorArena>();
    // SAFETY: `base` is aligned for the arena and `total` ≥ BUFFER_OFFSET + buffer_len writable
    // bytes (checked above); each field is written through a raw place, never read before.
    unsafe {
        addr_of_mut!((*a).magic).write(0);
        addr_of_mut!((*a).model).write(model);
        addr_of_mut!((*a).layout).write(layout);
        addr_of_mut!((*a).params).write(DetectorParams::default());
        addr_of_mut!((*a).cns).write(CnsConfig::default());
        addr_of_mut!((*a).has_pair).write(false);
        addr_of_mut!((*a).search).write(GlobalSearch::new());
        base.add(BUFFER_OFFSET).write_bytes(0, layout.buffer_len());
        addr_of_mut!((*a).magic).write(DetectorArena::MAGIC);
        out.write(a.cast());
    }
    Ok(())
}

/// The arena and its CNS buffer.
///
/// # Safety
/// `d` must be NULL or a handle of a detector whose storage lives.
unsafe fn parts<'a>(
    d: *mut GrabDetector,
) -> Result<(&'a mut DetectorArena, &'a mut [u8]), GrabStatus> {
    // SAFETY: the caller's contract.
    let a = unsafe { util::arena::<DetectorArena, _>(d)? };
    // SAFETY: the magic says init laid the storage out: the arena, then `buffer_len` bytes at
    // BUFFER_OFFSET, all initialised; the two do not overlap, and nothing else refers to them
    // during this call (one thread per handle, the contract).
    unsafe {
        let len = (*a).layout.buffer_len();
        let buffer = core::slice::from_raw_parts_mut(a.cast::<u8>().add(BUFFER_OFFSET), len);
        Ok((&mut *a, buffer))
    }
}

/// Compute the CNS images (three resolutions, both cameras) of a stereo pair, for the next
/// `grab_detector_search` / `grab_detector_track` calls. The pair is read during this call only.
///
/// Returns `GRAB_E_BAD_IMAGE` for an image whose pointer, length and stride do not fit,
/// `GRAB_E_IMAGE_SIZE` for a pair of another size than the detector's.
///
/// # Safety
/// `detector` must be a live handle (or NULL); `pair` must be NULL or point to a readable
/// `GrabStereoPair` whose images are readable for their `len` bytes.
#[no_mangle]
pub unsafe extern "C" fn grab_detector_set_pair(
    detector: *mut GrabDetector,
    pair: *const GrabStereoPair,
) -> GrabStatus {
    util::status((|| {
        // SAFETY: the caller's contract, passed on.
        let (a, buffer) = unsafe { parts(detector)? };
        // SAFETY: as above.
        let pair = unsafe { util::read_in(pair)?.to_core()? };
        let size = a.layout.size(0);
        for img in [&pair.left.image, &pair.right.image] {
            if (img.width(), img.height()) != size {
                return Err(GRAB_E_IMAGE_SIZE);
            }
        }
        a.has_pair = false;
        a.layout
            .compute(&pair, &a.cns, buffer)
            .map_err(|_| GRAB_E_BAD_IMAGE)?;
        a.has_pair = true;
        Ok(())
    })())
}

fn rig_for(a: &DetectorArena, rig: *const GrabStereoRig) -> Result<StereoRig, GrabStatus> {
    // SAFETY: the caller of the extern function passed a readable rig or NULL (its contract).
    let rig = unsafe { util::read_in(rig)? }.to_core()?;
    if (rig.left.width as usize, rig.left.height as usize) != a.layout.size(0) {
        return Err(GRAB_E_IMAGE_SIZE);
    }
    Ok(rig)
}

/// The global search over the whole pair set last, then the refinement of its best candidates —
/// exactly what `grab detect` does (same result, bit for bit). Writes the best pose to `*result`
/// (`found` by the detector's calibrated decision, as `grab detect`).
///
/// `rig` is the pair's calibration (`up_in_left` from head kinematics and the IMU on the robot);
/// its size must be the detector's.
///
/// # Safety
/// `detector` a live handle or NULL; `rig` readable or NULL; `result` writable or NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_detector_search(
    detector: *mut GrabDetector,
    rig: *const GrabStereoRig,
    result: *mut GrabDetection,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(result)?;
        // SAFETY: the caller's contract, passed on.
        let (a, buffer) = unsafe { parts(detector)? };
        let rig = rig_for(a, rig)?;
        if !a.has_pair {
            return Err(GRAB_E_NO_PAIR);
        }
        let mut scorer = a
            .layout
            .scorer::<SCORER_VERTICES, SCORER_POINTS>(buffer, &a.model, rig)
            .map_err(|_| GRAB_E_BAD_IMAGE)?;
        a.search.reset();
        let SearchProgress::Finished(r) = a.search.step(&mut scorer, &a.params.global, u32::MAX)
        else {
            // (A search with an unlimited budget always finishes.)
            return Err(GRAB_E_NO_PAIR);
        };
        a.search.reset();
        let j = judge(
            &mut scorer,
            r,
            &a.params.global.full_refine,
            &a.params.decision,
        );
        let r = j.refined;
        let detection = GrabDetection {
            found: j.accepted(a.params.accept, &a.params.decision),
            response: r.response,
            model_in_left: GrabPose::from_core(&r.pose),
            blocks: r.blocks,
            contrast: j.contrast,
            turn_known: j.turn.known,
        };
        // SAFETY: checked non-null, writable by the contract.
        unsafe { out.write(detection) };
        Ok(())
    })())
}

/// Track: refine `previous` (the pose of the last frame, model in the left camera) on the pair
/// set last, as the detector's tracking does each frame (two passes on thinned contours; a weak
/// result is refined again with a start scan and an upright restart, the better one wins).
/// Writes the pose to `*result` (`found` while the response stays at or above 0.5).
///
/// # Safety
/// `detector` a live handle or NULL; `rig` and `previous` readable or NULL; `result` writable or
/// NULL.
#[no_mangle]
pub unsafe extern "C" fn grab_detector_track(
    detector: *mut GrabDetector,
    rig: *const GrabStereoRig,
    previous: *const GrabPose,
    result: *mut GrabDetection,
) -> GrabStatus {
    util::status((|| {
        let out = util::out(result)?;
        // SAFETY: the caller's contract, passed on.
        let (a, buffer) = unsafe { parts(detector)? };
        let rig = rig_for(a, rig)?;
        // SAFETY: readable or NULL (the contract).
        let pose = unsafe { util::read_in(previous)? }.to_valid()?;
        if !a.has_pair {
            return Err(GRAB_E_NO_PAIR);
        }
        let mut scorer = a
            .layout
            .scorer::<SCORER_VERTICES, SCORER_POINTS>(buffer, &a.model, rig)
            .map_err(|_| GRAB_E_BAD_IMAGE)?;
        // As `Detector::frame` tracks.
        let p = &a.params;
        let mut r = refine(&mut scorer, Shape::Full, &pose, &p.track);
        if let (true, Some(recover)) = (r.response < p.lost, &p.recover) {
            let again = refine(&mut scorer, Shape::Full, &pose, recover);
            let blocks = r.blocks.saturating_add(again.blocks);
            if again.response > r.response {
                r = again;
            }
            r.blocks = blocks;
        }
        let detection = GrabDetection {
            found: r.response >= p.lost,
            response: r.response,
            model_in_left: GrabPose::from_core(&r.pose),
            blocks: r.blocks,
            contrast: 0.0,
            turn_known: false,
        };
        // SAFETY: checked non-null, writable by the contract.
        unsafe { out.write(detection) };
        Ok(())
    })())
}
