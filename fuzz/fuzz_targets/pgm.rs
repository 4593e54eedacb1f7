//! The binary PGM reader (`grab cns --image`, `grab detect --left/--right`): an image that parses
//! has a positive size within the limit and `width·height` samples, and it reads back the same
//! when written with `write_pgm`'s header.
#![no_main]

use grab_cli::formats::image::{parse_gray, parse_pgm};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let r = parse_pgm(data);
    if !data.starts_with(b"\x89PNG") {
        assert_eq!(
            parse_gray(data),
            r,
            "read_gray dispatches to the PGM reader"
        );
    }
    let img = match r {
        Ok(img) => img,
        Err(e) => {
            assert!(!e.is_empty());
            return;
        }
    };
    assert!(img.width >= 1 && img.height >= 1);
    assert_eq!(img.data.len(), img.width * img.height);
    let _ = img.view();
    let mut again = format!("P5\n{} {}\n255\n", img.width, img.height).into_bytes();
    again.extend_from_slice(&img.data);
    assert_eq!(parse_pgm(&again).as_ref(), Ok(&img));
});
