//! The PNG reader (`grab cns --image`, `grab detect --left/--right`; any colour type and depth,
//! converted to luminance), on the bytes as given and with the chunk CRCs fixed: an image that
//! decodes has a positive size within the limit and `width·height` samples, and a grey PNG of
//! those samples decodes to the same image.
#![no_main]

use grab_cli::formats::image::{parse_gray, parse_png, GrayBuf};
use grab_fuzz::fix_png_crcs;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    check(data);
    if data.len() > 8 {
        check(&fix_png_crcs(data));
    }
});

fn check(data: &[u8]) {
    let r = parse_png(data);
    if data.starts_with(b"\x89PNG") {
        assert_eq!(
            parse_gray(data),
            r,
            "read_gray dispatches to the PNG reader"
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
    assert_eq!(parse_png(&encode_gray(&img)).as_ref(), Ok(&img));
}

fn encode_gray(img: &GrayBuf) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width as u32, img.height as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("PNG header");
        w.write_image_data(&img.data).expect("PNG data");
    }
    out
}
