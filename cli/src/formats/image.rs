//! 8-bit grey images: binary PGM (P5) read and write, PNG read (converted to luminance).

use std::path::Path;

use crate::cli_err;
use crate::cmd::CmdResult;

/// Most pixels an image file may have (4096 × 4096; the NAO's cameras give 640 × 480). A header
/// that claims more is an error before anything is allocated for the image.
pub const MAX_IMAGE_PIXELS: usize = 1 << 24;

/// An owned grey image, stride = width.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayBuf {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width·height` bytes, row-major.
    pub data: Vec<u8>,
}

impl GrayBuf {
    /// A core view of this image.
    pub fn view(&self) -> grab_core::image::GrayImage<'_> {
        grab_core::image::GrayImage::new_checked(&self.data, self.width, self.height, self.width)
            .expect("GrayBuf keeps data.len() == width*height with both non-zero")
    }
}

/// Read a PGM (P5, maxval ≤ 255) or PNG file, choosing by content, not by name.
pub fn read_gray(path: &Path) -> CmdResult<GrayBuf> {
    let bytes = std::fs::read(path).map_err(|e| cli_err!("cannot read {}: {e}", path.display()))?;
    parse_gray(&bytes).map_err(|e| cli_err!("{}: {e}", path.display()))
}

/// Parse the bytes of a PGM (P5) or PNG image, choosing by content (what [`read_gray`] does).
pub fn parse_gray(bytes: &[u8]) -> Result<GrayBuf, String> {
    if bytes.starts_with(b"\x89PNG") {
        parse_png(bytes)
    } else {
        parse_pgm(bytes)
    }
}

/// Parse a binary PGM (P5) with 8-bit samples. Comments (`#`) in the header are allowed.
///
/// ```
/// let img = grab_cli::formats::image::parse_pgm(b"P5\n# hi\n2 1\n255\n\x00\xff").unwrap();
/// assert_eq!((img.width, img.height, img.data), (2, 1, vec![0, 255]));
/// assert!(grab_cli::formats::image::parse_pgm(b"P2\n2 1\n255\n0 255").is_err());
/// ```
pub fn parse_pgm(bytes: &[u8]) -> Result<GrayBuf, String> {
    let mut pos = 0usize;
    let token = |pos: &mut usize| -> Result<String, String> {
        loop {
            while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
                *pos += 1;
            }
            if *pos < bytes.len() && bytes[*pos] == b'#' {
                while *pos < bytes.len() && bytes[*pos] != b'\n' {
                    *pos += 1;
                }
                continue;
            }
            break;
        }
        let start = *pos;
        while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() && bytes[*pos] != b'#' {
            *pos += 1;
        }
        if start == *pos {
            return Err("truncated PGM header".into());
        }
        Ok(String::from_utf8_lossy(&bytes[start..*pos]).into_owned())
    };
    let magic = token(&mut pos)?;
    if magic != "P5" {
        return Err(format!(
            "not a binary PGM (magic {magic:?}, expected \"P5\"; PNG is also accepted)"
        ));
    }
    let num = |s: String, what: &str| -> Result<usize, String> {
        s.parse::<usize>()
            .map_err(|_| format!("bad PGM {what} {s:?}"))
    };
    let width = num(token(&mut pos)?, "width")?;
    let height = num(token(&mut pos)?, "height")?;
    let maxval = num(token(&mut pos)?, "maxval")?;
    if width == 0 || height == 0 {
        return Err(format!("PGM has zero size {width}x{height}"));
    }
    if maxval == 0 || maxval > 255 {
        return Err(format!(
            "PGM maxval {maxval} is not supported (only 8-bit, 1..=255)"
        ));
    }
    // Exactly one whitespace byte separates the header from the samples.
    if pos >= bytes.len() || !bytes[pos].is_ascii_whitespace() {
        return Err("truncated PGM header".into());
    }
    pos += 1;
    let n = width
        .checked_mul(height)
        .filter(|&n| n <= MAX_IMAGE_PIXELS)
        .ok_or_else(|| too_large("PGM", width, height))?;
    let data = bytes
        .get(pos..)
        .and_then(|rest| rest.get(..n))
        .ok_or_else(|| {
            format!(
                "PGM pixel data truncated: {} of {n} bytes",
                bytes.len().saturating_sub(pos)
            )
        })?;
    let data = if maxval == 255 {
        data.to_vec()
    } else {
        data.iter()
            .map(|&v| {
                ((v.min(maxval as u8) as u32 * 255 + maxval as u32 / 2) / maxval as u32) as u8
            })
            .collect()
    };
    Ok(GrayBuf {
        width,
        height,
        data,
    })
}

/// Decode a PNG (any colour type and depth) to 8-bit luminance.
pub fn parse_png(bytes: &[u8]) -> Result<GrayBuf, String> {
    check_palette_chunks(bytes)?;
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("bad PNG: {e}"))?;
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    if w.checked_mul(h).is_none_or(|n| n > MAX_IMAGE_PIXELS) {
        return Err(too_large("PNG", w, h));
    }
    let size = reader.output_buffer_size().ok_or("PNG too large")?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("bad PNG: {e}"))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let ch = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("indexed PNG was not expanded".into()),
    };
    let stride = info.line_size;
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &buf[y * stride..y * stride + w * ch];
        for px in row.chunks_exact(ch) {
            data.push(if ch >= 3 {
                // ITU-R BT.601 luma, as a camera's Y channel.
                ((77 * px[0] as u32 + 150 * px[1] as u32 + 29 * px[2] as u32 + 128) >> 8) as u8
            } else {
                px[0]
            });
        }
    }
    if w == 0 || h == 0 {
        return Err("PNG has zero size".into());
    }
    Ok(GrayBuf {
        width: w,
        height: h,
        data,
    })
}

/// The `png` crate (0.18.1) panics while expanding a palette whose `PLTE` chunk is not a whole
/// number of RGB entries (an error by the PNG specification; found by fuzzing): refuse it before
/// decoding.
fn check_palette_chunks(bytes: &[u8]) -> Result<(), String> {
    let mut at = 8;
    while let Some(h) = bytes.get(at..at + 8) {
        let len = u32::from_be_bytes([h[0], h[1], h[2], h[3]]) as usize;
        if &h[4..8] == b"PLTE" && len % 3 != 0 {
            return Err(format!(
                "bad PNG: palette of {len} bytes (not whole RGB entries)"
            ));
        }
        match at.checked_add(len).and_then(|a| a.checked_add(12)) {
            Some(next) => at = next,
            None => break,
        }
    }
    Ok(())
}

fn too_large(what: &str, width: usize, height: usize) -> String {
    format!("{what} of {width}x{height} pixels is too large (at most {MAX_IMAGE_PIXELS} pixels)")
}

/// Write a binary PGM (P5), creating the folder.
pub fn write_pgm(path: &Path, data: &[u8], width: usize, height: usize) -> CmdResult {
    if data.len() < width * height {
        return Err(cli_err!("image buffer too short for {width}x{height}"));
    }
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .map_err(|e| cli_err!("cannot create {}: {e}", dir.display()))?;
        }
    }
    let mut out = format!("P5\n{width} {height}\n255\n").into_bytes();
    out.extend_from_slice(&data[..width * height]);
    std::fs::write(path, out).map_err(|e| cli_err!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_round_trip_and_bad_inputs() {
        let dir = std::env::temp_dir().join(format!("grab-pgm-{}", std::process::id()));
        let p = dir.join("a.pgm");
        write_pgm(&p, &[1, 2, 3, 4, 5, 6], 3, 2).unwrap();
        let g = read_gray(&p).unwrap();
        assert_eq!(
            (g.width, g.height, g.data.clone()),
            (3, 2, vec![1, 2, 3, 4, 5, 6])
        );
        for bad in [
            &b""[..],
            b"P5",
            b"P5\n3 2\n255\n\x01\x02",
            b"P5\n0 2\n255\n",
            b"P5\n3 2\n65535\n",
            b"P5\n-3 2\n255\n",
            b"P6\n1 1\n255\n\x00\x00\x00",
        ] {
            assert!(parse_pgm(bad).is_err(), "{bad:?}");
        }
        assert!(read_gray(&dir.join("missing.pgm")).is_err());
        let _ = std::fs::remove_dir_all(dir);
    }

    /// Fuzz finding (`fuzz/FINDINGS.md`): a PNG header claiming 24 × 50 331 648 pixels made the
    /// reader allocate its 1.2 GB output before looking at the data. Both readers now refuse
    /// images of more than `MAX_IMAGE_PIXELS` pixels from the header alone. (A PGM claiming
    /// `usize::MAX` × 1 pixels also overflowed `pos + n` in debug builds.)
    #[test]
    fn headers_claiming_huge_images_are_errors_before_any_allocation() {
        let png = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR\x00\x00\x00\x18\x03\x00\x00\x00\x10\x00\x00\x00\x00\x43\x84\x02\x54\
                    \x00\x00\x00\x00IDAT\x35\xaf\x06\x1e\x00\x00\x00\x00IEND\xae\x42\x60\x82";
        let e = parse_png(png).unwrap_err();
        assert!(e.contains("24x50331648") && e.contains("too large"), "{e}");
        assert_eq!(parse_gray(png).unwrap_err(), e);
        for pgm in [
            &b"P5 18446744073709551615 1 255 \x00"[..],
            b"P5 4294967296 4294967296 255 \x00",
            b"P5 4097 4096 255 \x00",
        ] {
            let e = parse_pgm(pgm).unwrap_err();
            assert!(e.contains("too large"), "{e}");
        }
        // At the limit the header is fine; the data is what is missing.
        let e = parse_pgm(b"P5 4096 4096 255 \x00").unwrap_err();
        assert!(e.contains("truncated"), "{e}");
    }

    /// A PNG of a 2 × 1 indexed image with the given PLTE and tRNS chunk data (CRCs correct).
    fn indexed_png(plte: &[u8], trns: &[u8]) -> Vec<u8> {
        let chunk = |out: &mut Vec<u8>, kind: &[u8], data: &[u8]| {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let start = out.len();
            out.extend_from_slice(kind);
            out.extend_from_slice(data);
            let crc = grab_core::crc32::crc32(&out[start..]);
            out.extend_from_slice(&crc.to_be_bytes());
        };
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        chunk(&mut out, b"IHDR", &[0, 0, 0, 2, 0, 0, 0, 1, 8, 3, 0, 0, 0]);
        chunk(&mut out, b"PLTE", plte);
        if !trns.is_empty() {
            chunk(&mut out, b"tRNS", trns);
        }
        // zlib, one stored block: filter byte 0 and the indices 0, 1.
        let raw = [0u8, 0, 1];
        let (mut a, mut b) = (1u32, 0u32);
        for &x in &raw {
            a = (a + x as u32) % 65_521;
            b = (b + a) % 65_521;
        }
        let mut z = vec![0x78, 0x01, 1, 3, 0, 0xfc, 0xff];
        z.extend_from_slice(&raw);
        z.extend_from_slice(&((b << 16) | a).to_be_bytes());
        chunk(&mut out, b"IDAT", &z);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    /// Fuzz finding (`fuzz/FINDINGS.md`): the `png` crate panicked (slice index out of range in
    /// its palette expansion) on a `PLTE` chunk of 49 bytes; a palette that is not whole RGB
    /// entries is an error now.
    #[test]
    fn broken_palettes_are_errors_not_panics() {
        let plte = [0, 0, 0, 255, 255, 255];
        let g = parse_png(&indexed_png(&plte, &[])).unwrap();
        assert_eq!((g.width, g.height, g.data), (2, 1, vec![0, 255]));
        assert!(parse_png(&indexed_png(&plte, &[0, 128])).is_ok());
        let e = parse_png(&indexed_png(&[0, 0, 0, 255, 255, 255, 7], &[])).unwrap_err();
        assert!(e.contains("palette of 7 bytes"), "{e}");
        // More transparency entries than colours: no panic either.
        let _ = parse_png(&indexed_png(&plte, &[0, 0, 0, 0, 0]));
    }

    #[test]
    fn low_maxval_is_rescaled() {
        let g = parse_pgm(b"P5 2 1 15 \x00\x0f").unwrap();
        assert_eq!(g.data, vec![0, 255]);
    }
}
