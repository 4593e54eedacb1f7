//! The reachability map reader (`grab reach query|plot`, `grab plan`, the grasp selection every
//! frame): `ReachMap::parse` with the capacities the program uses (`usize::MAX` in the commands,
//! the 24³ default in the core), on the bytes as given and with the CRC fixed. A map that parses
//! writes back to exactly its bytes, and its queries stay inside it.
#![no_main]

use glam::Vec3;
use grab_core::reach::map::DEFAULT_CAPACITY;
use grab_core::reach::spiral::DIRECTION_COUNT;
use grab_core::reach::{DirectionSet, ReachMap, ShoulderPosition};
use grab_fuzz::fix_reach_blob;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let fixed = fix_reach_blob(data);
    for bytes in [Some(data), fixed.as_deref()].into_iter().flatten() {
        let any = ReachMap::<{ usize::MAX }>::parse(bytes);
        let core = ReachMap::<DEFAULT_CAPACITY>::parse(bytes);
        match (&any, &core) {
            (Ok(a), Ok(c)) => assert_eq!(a.geometry(), c.geometry()),
            (Err(_), Ok(_)) => panic!("the bounded reader accepted what the unbounded rejected"),
            _ => {}
        }
        if let Ok(map) = any {
            check(&map, bytes);
        }
    }
});

fn check(map: &ReachMap<'_, { usize::MAX }>, bytes: &[u8]) {
    let g = *map.geometry();
    let n = g.cell_count();
    assert!(n > 0);
    assert_eq!(g.blob_len(), bytes.len());
    assert!(g.cell_size.is_finite() && g.cell_size > 0.0 && g.origin.is_finite());
    // Every field is checked, so writing the geometry and the cells gives the bytes back.
    let cells: Vec<DirectionSet> = (0..n).map(|i| map.cell_linear(i)).collect();
    let mut out = vec![0u8; g.blob_len()];
    g.write_blob(&cells, &mut out)
        .expect("geometry of a parsed map writes");
    assert!(
        out == bytes,
        "a parsed map does not write back to its bytes"
    );
    assert!(map.cell_linear(n).is_empty());

    // Queries at points spread over the cube (and outside it) in every posture.
    let lo = g.origin;
    let size = Vec3::new(g.cells[0] as f32, g.cells[1] as f32, g.cells[2] as f32) * g.cell_size;
    let mut seed = bytes.len() as u32 ^ 0x9e37_79b9;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 17;
        seed ^= seed << 5;
        (seed as f32 / u32::MAX as f32) * 1.4 - 0.2
    };
    for _ in 0..16 {
        let rel = Vec3::new(next(), next(), next());
        let p_shoulder = lo + rel * size;
        let wanted = Vec3::new(next(), next(), next()) - 0.5;
        for sh in ShoulderPosition::ALL {
            // A point of the standing frame whose shoulder-frame image is `p_shoulder` at `Stand`.
            let p = p_shoulder + map.to_shoulder(Vec3::ZERO, ShoulderPosition::Stand) * -1.0;
            if let Some(c) = map.cell_of(p, sh) {
                let l = g.linear(c).expect("a cell of the map has a payload index");
                assert!(l < n);
                assert_eq!(g.cell_at(l), Some(c));
                let (c2, set) = map.directions_at(p, sh).expect("same cell");
                assert_eq!((c2, set), (c, map.cell_linear(l)));
            }
            if let Some(r) = map.nearest_reachable(p, wanted, sh) {
                assert!(r.index < DIRECTION_COUNT);
                let (_, set) = map.directions_at(p, sh).expect("a hit is inside");
                assert!(set.contains(r.index));
                assert!(
                    r.angle.is_finite() && (0.0..=std::f32::consts::PI + 1e-6).contains(&r.angle)
                );
                assert!((r.direction.length() - 1.0).abs() < 1e-4);
            }
        }
    }
}
