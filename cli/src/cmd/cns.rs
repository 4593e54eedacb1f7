//! `grab cns`: the CNS image of equation (3) as NumPy float32 (H, W, 2), optionally as a picture.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use grab_core::vision::cns::{compute_cns_with, dequantize, CnsConfig};
use grab_core::vision::kernels::Kernel;

use super::CmdResult;
use crate::cli_err;
use crate::figures::cns_picture;
use crate::formats::image::read_gray;
use crate::formats::npy::write_f32;

/// Arguments of `grab cns`.
#[derive(Args, Debug)]
pub struct CnsArgs {
    /// Input image: binary PGM (P5, 8 bit) or PNG (converted to luminance).
    #[arg(long)]
    image: PathBuf,
    /// Output `.npy`: float32, shape (H, W, 2), channel 0 = x (right), 1 = y (down), values
    /// (b − 128)/128 of the kernel's bytes, 1-pixel border 0.
    #[arg(long)]
    out: PathBuf,
    /// Regulariser σ in intensity units (256·σ² under the square root), 0.0625..=255.
    #[arg(long, default_value_t = 1.0)]
    sigma: f32,
    /// Also write a picture: hue = gradient direction, brightness = |cns|.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Kernel: scalar, sse2, ssse3 or avx2 (default: the fastest this CPU has). All give the
    /// same bytes.
    #[arg(long)]
    kernel: Option<String>,
}

/// Run `grab cns`.
pub fn run(args: &CnsArgs) -> CmdResult {
    let config = CnsConfig::with_sigma(args.sigma).map_err(|e| cli_err!("--sigma: {e}"))?;
    let kernel = match &args.kernel {
        None => Kernel::best(),
        Some(name) => {
            let k = Kernel::from_name(name).ok_or_else(|| {
                cli_err!("--kernel {name:?}: expected one of scalar, sse2, ssse3, avx2")
            })?;
            if !k.is_available() {
                return Err(cli_err!("--kernel {name}: this CPU cannot run it"));
            }
            k
        }
    };
    let img = read_gray(&args.image)?;
    let (w, h) = (img.width, img.height);
    let mut buf = vec![0u8; 2 * w * h];
    let t = Instant::now();
    let cns = compute_cns_with(kernel, &img.view(), &config, &mut buf)
        .map_err(|e| cli_err!("{}: {e}", args.image.display()))?;
    let micros = t.elapsed().as_secs_f64() * 1e6;
    let values: Vec<f32> = cns.data().iter().map(|&b| dequantize(b)).collect();
    write_f32(&args.out, &values, &[h, w, 2])?;
    if let Some(png) = &args.png {
        cns_picture(cns.data(), w, h).write_png(png)?;
    }
    let v = serde_json::json!({
        "width": w,
        "height": h,
        "sigma": config.sigma(),
        "kernel": kernel.name(),
        "out": args.out.display().to_string(),
        "png": args.png.as_ref().map(|p| p.display().to_string()),
        "timings_us": { "cns": micros },
    });
    println!("{v}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::image::write_pgm;

    fn args(dir: &std::path::Path, sigma: f32, kernel: Option<&str>) -> CnsArgs {
        CnsArgs {
            image: dir.join("in.pgm"),
            out: dir.join("out.npy"),
            sigma,
            png: Some(dir.join("out.png")),
            kernel: kernel.map(str::to_string),
        }
    }

    #[test]
    fn writes_the_contract_npy_and_rejects_bad_input() {
        let dir = std::env::temp_dir().join(format!("grab-cns-{}", std::process::id()));
        let (w, h) = (13usize, 7usize);
        let px: Vec<u8> = (0..w * h)
            .map(|i| if i % w > 6 { 220 } else { 30 })
            .collect();
        write_pgm(&dir.join("in.pgm"), &px, w, h).unwrap();
        run(&args(&dir, 1.0, Some("scalar"))).unwrap();
        let bytes = std::fs::read(dir.join("out.npy")).unwrap();
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
        assert!(header.contains("'shape': (7, 13, 2)"), "{header}");
        let vals: Vec<f32> = bytes[10 + hlen..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(vals.len(), w * h * 2);
        let at = |x: usize, y: usize, c: usize| vals[(y * w + x) * 2 + c];
        for x in 0..w {
            assert_eq!((at(x, 0, 0), at(x, 0, 1), at(x, h - 1, 0)), (0.0, 0.0, 0.0));
        }
        // The step between columns 6|7 points right (channel 0 > 0), no vertical part.
        assert!(at(6, 3, 0) > 0.7 && at(7, 3, 0) > 0.7 && at(6, 3, 1) == 0.0);
        assert_eq!(at(3, 3, 0), 0.0);
        assert!(dir.join("out.png").exists());

        assert!(run(&args(&dir, 0.0, None)).is_err());
        assert!(run(&args(&dir, 1.0, Some("neon"))).is_err());
        std::fs::write(dir.join("in.pgm"), b"P5\n2 2\n255\n\x00\x00\x00\x00").unwrap();
        assert!(run(&args(&dir, 1.0, None)).is_err(), "2x2 is under 3x3");
        std::fs::write(dir.join("in.pgm"), b"not an image").unwrap();
        assert!(run(&args(&dir, 1.0, None)).is_err());
        let _ = std::fs::remove_dir_all(dir);
    }
}
