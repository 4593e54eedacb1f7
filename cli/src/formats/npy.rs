//! NumPy `.npy` (format version 1.0) writer for little-endian float32 arrays.

use std::path::Path;

use crate::cli_err;
use crate::cmd::CmdResult;

/// Encode a C-order float32 array of the given shape as `.npy` bytes.
///
/// ```
/// let b = grab_cli::formats::npy::encode_f32(&[1.0, 2.0], &[2]).unwrap();
/// assert_eq!(&b[..6], b"\x93NUMPY");
/// assert_eq!(b.len() % 16, 8 % 16); // 64-byte aligned header + 8 data bytes
/// ```
pub fn encode_f32(data: &[f32], shape: &[usize]) -> Result<Vec<u8>, String> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(format!(
            "shape {shape:?} holds {n} values, got {}",
            data.len()
        ));
    }
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if shape.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Magic (6) + version (2) + header length (2) + header, padded with spaces to 64 bytes, ending in \n.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Write a float32 array as `.npy`.
pub fn write_f32(path: &Path, data: &[f32], shape: &[usize]) -> CmdResult {
    let bytes = encode_f32(data, shape).map_err(|e| cli_err!("{e}"))?;
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .map_err(|e| cli_err!("cannot create {}: {e}", dir.display()))?;
        }
    }
    std::fs::write(path, bytes).map_err(|e| cli_err!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        let b = encode_f32(&[0.5; 12], &[2, 3, 2]).unwrap();
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(h.contains("'shape': (2, 3, 2)"));
        assert!(h.ends_with('\n'));
        assert_eq!(&b[10 + hlen..10 + hlen + 4], &0.5f32.to_le_bytes());
        assert!(encode_f32(&[1.0], &[2]).is_err());
    }
}
