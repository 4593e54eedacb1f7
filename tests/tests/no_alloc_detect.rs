//! Zero allocation, proven, for the detector's per-frame work: the half-resolution image, both
//! levels' CNS images, a whole global search spread over frames, and tracking frames, all on a
//! rendered scene under a counting global allocator.

use glam::Vec3;
use grab_core::detect::model_scorer::ModelScorer;
use grab_core::detect::tracker::{Detector, DetectorParams};
use grab_core::image::GrayImage;
use grab_core::model::blob::Model;
use grab_core::vision::cns::{cns_len, compute_cns, CnsConfig, CnsImage};
use grab_core::vision::pyramid::{half_image, half_size};
use grab_hal_mock::mug::mug;
use grab_hal_mock::render::RandomScene;
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn search_and_tracking_do_not_allocate() {
    let blob = grab_cli::cmd::model::builtin_mug_model().unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let scene = RandomScene::generate(11, &mug(), Vec3::Z, true);
    let (w, h) = (
        scene.rig.left.width as usize,
        scene.rig.left.height as usize,
    );
    let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
    scene.render(0, &mut l, &mut r);
    let (hw, hh) = half_size(w, h);
    let n = cns_len(w, h).unwrap();
    let hn = cns_len(hw, hh).unwrap();
    let (mut lc, mut rc) = (vec![0u8; n], vec![0u8; n]);
    let (mut lh, mut rh) = (vec![0u8; hn], vec![0u8; hn]);
    let (mut ls, mut rs) = (vec![0u8; hw * hh], vec![0u8; hw * hh]);
    let config = CnsConfig::default();
    // The per-frame image work.
    let ((), allocs) = count_allocations(|| {
        for (img, full, small, half) in [
            (&l, &mut lc, &mut ls, &mut lh),
            (&r, &mut rc, &mut rs, &mut rh),
        ] {
            let g = GrayImage::new_checked(img, w, h, w).unwrap();
            compute_cns(&g, &config, full).unwrap();
            half_image(&g, small).unwrap();
            let gs = GrayImage::new_checked(small, hw, hh, hw).unwrap();
            compute_cns(&gs, &config, half).unwrap();
        }
    });
    assert_eq!(allocs, 0, "the image work allocated");
    fn cns(b: &[u8], w: usize, h: usize) -> CnsImage<'_> {
        CnsImage::new_checked(b, w, h).unwrap()
    }
    let mut scorer: Box<ModelScorer<'_, 2048, 2048>> = Box::new(
        ModelScorer::new(&model, scene.rig, cns(&lc, w, h), cns(&rc, w, h))
            .with_coarse(cns(&lh, hw, hh), cns(&rh, hw, hh)),
    );
    let params = DetectorParams {
        patches_per_frame: 17,
        ..DetectorParams::default()
    };
    let mut detector: Box<Detector<8>> = Box::new(Detector::new(params));
    let (frames, allocs) = count_allocations(|| {
        let mut tracked = 0;
        let mut frames = 0;
        while tracked < 5 && frames < 40 {
            frames += 1;
            if detector.frame(scorer.as_mut()).pose.is_some() {
                tracked += 1;
            }
        }
        frames
    });
    assert_eq!(allocs, 0, "the detector allocated");
    assert!(frames < 40, "the mug was never found");
}
