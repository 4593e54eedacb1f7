//! Wavefront OBJ meshes: read (`v`, `f`, `o`/`g`/`usemtl` as face labels) and write.
//!
//! Faces accept every index form — `i`, `i/j`, `i/j/k`, `i//k` — and negative (relative)
//! indices; polygons are fan-triangulated. Texture coordinates, normals, smoothing groups,
//! materials libraries, lines and unknown statements are ignored. Every error names its line.

use std::fmt::Write as _;

use glam::Vec3;
use grab_hal_mock::render::Mesh;

/// Most `v` lines [`parse_obj`] accepts (before welding; the model blob holds at most 65 535
/// welded vertices).
pub const MAX_OBJ_VERTICES: usize = 1 << 20;

/// A parse error with its 1-based line number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObjError {
    /// Line number (1-based; for an empty file, the number of lines).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for ObjError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for ObjError {}

/// What was read besides the mesh.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ObjStats {
    /// `f` lines.
    pub polygons: usize,
    /// Polygons with more than three corners (fan-triangulated).
    pub triangulated: usize,
}

/// Parse OBJ text with the default vertex limit.
///
/// ```
/// let (m, _) = grab_cli::formats::obj::parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\ng top\nf 1/1 2//3 -1/2/3 3\n").unwrap();
/// assert_eq!(m.faces, vec![[0, 1, 3], [0, 3, 2]]);
/// assert_eq!(m.label_names, vec!["top".to_string()]);
/// let e = grab_cli::formats::obj::parse_obj("v 0 0 0\nf 1 2 3\n").unwrap_err();
/// assert_eq!(e.line, 2);
/// ```
pub fn parse_obj(text: &str) -> Result<(Mesh, ObjStats), ObjError> {
    parse_obj_limited(text, MAX_OBJ_VERTICES)
}

/// Parse OBJ text accepting at most `max_vertices` `v` lines.
pub fn parse_obj_limited(text: &str, max_vertices: usize) -> Result<(Mesh, ObjStats), ObjError> {
    let mut mesh = Mesh::default();
    let mut stats = ObjStats::default();
    let mut current: Option<String> = None;
    let mut current_label: Option<u16> = None;
    let mut lines = 0;
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        lines = line;
        let err = |message: String| ObjError { line, message };
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut tok = content.split_whitespace();
        let Some(key) = tok.next() else { continue };
        match key {
            "v" => {
                let mut c = [0f32; 3];
                for (i, slot) in c.iter_mut().enumerate() {
                    let t = tok
                        .next()
                        .ok_or_else(|| err(format!("vertex needs 3 coordinates, got {i}")))?;
                    let x: f32 = t
                        .parse()
                        .map_err(|_| err(format!("bad vertex coordinate {t:?}")))?;
                    if !x.is_finite() {
                        return Err(err(format!("vertex coordinate {t:?} is not finite")));
                    }
                    *slot = x;
                }
                if mesh.vertices.len() >= max_vertices {
                    return Err(err(format!("too many vertices (limit {max_vertices})")));
                }
                mesh.vertices.push(Vec3::from_array(c));
            }
            "f" => {
                let mut idx = Vec::new();
                for t in tok {
                    let first = t.split('/').next().unwrap_or("");
                    let i: i64 = first
                        .parse()
                        .map_err(|_| err(format!("bad face index {t:?}")))?;
                    let nv = mesh.vertices.len() as i64;
                    let abs = if i > 0 { i - 1 } else { nv + i };
                    if i == 0 || abs < 0 || abs >= nv {
                        return Err(err(format!(
                            "face index {i} out of range (there are {nv} vertices so far)"
                        )));
                    }
                    idx.push(abs as u32);
                }
                if idx.len() < 3 {
                    return Err(err(format!(
                        "a face needs at least 3 vertices, got {}",
                        idx.len()
                    )));
                }
                let label = match current_label {
                    Some(l) => l,
                    None => {
                        let name = current.clone().unwrap_or_else(|| "default".into());
                        let l = match mesh.label_names.iter().position(|x| *x == name) {
                            Some(p) => p,
                            None => {
                                if mesh.label_names.len() >= u16::MAX as usize {
                                    return Err(err("too many labels".into()));
                                }
                                mesh.label_names.push(name);
                                mesh.label_names.len() - 1
                            }
                        } as u16;
                        current_label = Some(l);
                        l
                    }
                };
                stats.polygons += 1;
                if idx.len() > 3 {
                    stats.triangulated += 1;
                }
                for k in 1..idx.len() - 1 {
                    mesh.faces.push([idx[0], idx[k], idx[k + 1]]);
                    mesh.labels.push(label);
                }
            }
            "o" | "g" | "usemtl" => {
                let name: Vec<&str> = tok.collect();
                current = Some(if name.is_empty() {
                    "default".into()
                } else {
                    name.join(" ")
                });
                current_label = None;
            }
            _ => {}
        }
    }
    if mesh.faces.is_empty() {
        return Err(ObjError {
            line: lines.max(1),
            message: if lines == 0 {
                "empty file: no faces".into()
            } else {
                "no faces in the file".into()
            },
        });
    }
    Ok((mesh, stats))
}

/// Write a mesh as OBJ text, one `g` group per label.
pub fn write_obj(mesh: &Mesh, comment: &str) -> String {
    let mut s = String::new();
    for l in comment.lines() {
        let _ = writeln!(s, "# {l}");
    }
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    let mut last = None;
    for (i, f) in mesh.faces.iter().enumerate() {
        let label = mesh.labels.get(i).copied().unwrap_or(0);
        if last != Some(label) {
            let name = mesh
                .label_names
                .get(label as usize)
                .cloned()
                .unwrap_or_else(|| format!("label{label}"));
            let _ = writeln!(s, "g {name}");
            last = Some(label);
        }
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ObjError {
        parse_obj(text).unwrap_err()
    }

    #[test]
    fn every_index_form_and_labels() {
        let text = "# a quad and a triangle\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nvn 0 0 1\no thing\nusemtl red\nf 1/1/1 2/1/1 3/1/1 4/1/1\ns off\ng other\nf -4//1 -2//1 -1//1\nusemtl red\nf 1 2 3\n";
        let (m, st) = parse_obj(text).unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3], [0, 1, 2]]);
        assert_eq!(m.label_names, vec!["red", "other"]);
        assert_eq!(m.labels, vec![0, 0, 1, 0]);
        assert_eq!(
            st,
            ObjStats {
                polygons: 3,
                triangulated: 1
            }
        );
    }

    #[test]
    fn bad_inputs_name_their_line() {
        assert_eq!(
            err(""),
            ObjError {
                line: 1,
                message: "empty file: no faces".into()
            }
        );
        assert_eq!(err("v 0 0 0\n\n").line, 2);
        let e = err("v 0 0 0\nv 1 x 0\n");
        assert_eq!(e.line, 2);
        assert!(e.message.contains("\"x\""), "{e}");
        assert_eq!(err("v 0 0\n").line, 1);
        let e = err("v 0 0 0\nv nan 0 0\n");
        assert!(e.line == 2 && e.message.contains("not finite"), "{e}");
        assert!(err("v inf 0 0\n").message.contains("not finite"));
        let e = err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
        assert!(e.line == 4 && e.message.contains("out of range"), "{e}");
        assert_eq!(err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n").line, 4);
        assert_eq!(err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n").line, 4);
        assert_eq!(err("v 0 0 0\nv 1 0 0\nf 1 2\n").line, 3);
        assert_eq!(err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 a 2\n").line, 4);
        // Indices refer to vertices defined so far.
        assert_eq!(err("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").line, 1);
        let many = "v 0 0 0\n".repeat(5) + "f 1 2 3\n";
        let e = parse_obj_limited(&many, 4).unwrap_err();
        assert!(
            e.line == 5 && e.message.contains("too many vertices"),
            "{e}"
        );
    }

    #[test]
    fn write_then_read_round_trips() {
        let mug = grab_hal_mock::mug::mug();
        let (back, _) = parse_obj(&write_obj(&mug, "mug")).unwrap();
        assert_eq!(back.faces, mug.faces);
        // Labels are numbered in order of first use; the names per face must agree.
        let names = |m: &Mesh| -> Vec<String> {
            m.labels
                .iter()
                .map(|&l| m.label_names[l as usize].clone())
                .collect()
        };
        assert!(names(&back) == names(&mug), "face labels differ");
        for (a, b) in back.vertices.iter().zip(&mug.vertices) {
            assert_eq!(a, b, "f32 Display round-trips exactly");
        }
    }
}
