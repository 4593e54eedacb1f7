//! 8-bit grey images: binary PGM (P5) read and write, PNG read (converted to luminance).

use std::path::Path;

use crate::cli_err;
use crate::cmd::CmdResult;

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
    let r = if bytes.starts_with(b"\x89PNG") {
        decode_png(&bytes)
    } else {
        parse_pgm(&bytes)
    };
    r.map_err(|e| cli_err!("{}: {e}", path.display()))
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
    let n = width.checked_mul(height).ok_or("PGM size overflows")?;
    let data = bytes.get(pos..pos + n).ok_or_else(|| {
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

fn decode_png(bytes: &[u8]) -> Result<GrayBuf, String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("bad PNG: {e}"))?;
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

    #[test]
    fn low_maxval_is_rescaled() {
        let g = parse_pgm(b"P5 2 1 15 \x00\x0f").unwrap();
        assert_eq!(g.data, vec![0, 255]);
    }
}
