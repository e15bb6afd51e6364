//! Wavefront OBJ: all objects and groups merged into one mesh, polygons fan-triangulated,
//! `vt`/`vn` kept when each vertex has one of them, vertex colours (`v x y z r g b`) kept
//! when every vertex has them. Materials are read with `tobj`'s MTL parser to find the
//! diffuse texture.
//!
//! The geometry statements are parsed here rather than by `tobj::load_obj`: tobj renumbers
//! vertices per object and drops the ones no face uses, while sample's contract is that the
//! vertex count and order are the file's `v` lines. Per-vertex fields, edited copies made in
//! another modeller and saved results all rely on vertex indices surviving a load.

use std::path::Path;

use glam::{Vec2, Vec3};

use crate::confine::confine;
use crate::error::{Parse, malformed};
use crate::raw::{RawMesh, fan};

const NONE: u32 = u32::MAX;

/// Resolves a 1-based (or negative, relative) OBJ index against `count` elements seen so far.
/// Positive indices may point forward (they are checked once the whole file is read).
fn resolve(token: &str, count: usize) -> Result<u32, String> {
    let i: i64 = token.parse().map_err(|_| format!("`{token}` is not an index"))?;
    match i {
        0 => Err("index 0 (OBJ indices start at 1)".into()),
        i if i > 0 => u32::try_from(i - 1).map_err(|_| format!("index {i} is too large")),
        i => {
            let back = i.unsigned_abs() as usize;
            if back > count {
                Err(format!("relative index {i} points before the first element"))
            } else {
                Ok((count - back) as u32)
            }
        }
    }
}

pub(crate) fn read(bytes: &[u8], model_dir: &Path, progress: &dyn Fn(f32)) -> Parse<RawMesh> {
    let text = crate::text::decode(bytes);
    let (start, len) = (text.as_ptr() as usize, text.len().max(1));
    let mut raw = RawMesh::default();
    let mut colors: Vec<Vec3> = Vec::new();
    let mut colored_lines = 0usize;
    let mut texcoords: Vec<Vec2> = Vec::new();
    let mut normals: Vec<Vec3> = Vec::new();
    // For each face corner, its (vertex, texcoord, normal) indices, to check per-vertex-ness.
    let mut corners: Vec<[u32; 3]> = Vec::new();
    let mut corner_lines: Vec<u32> = Vec::new();
    let mut polygon: Vec<u32> = Vec::new();
    let mut face_no = 0usize;
    let (mut lines_skipped, mut points_skipped) = (0usize, 0usize);
    let mut unknown: Vec<String> = Vec::new();
    let mut mtllibs: Vec<(usize, String)> = Vec::new();
    let mut nums = [0f32; 8];

    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        if i % (1 << 16) == 0 {
            progress(((line.as_ptr() as usize - start) as f64 / len as f64) as f32);
        }
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (keyword, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let place = || format!("line {line_no}");
        let parse_nums = |rest: &str, nums: &mut [f32; 8]| -> Parse<usize> {
            let mut n = 0;
            for t in rest.split_whitespace() {
                if n == nums.len() {
                    break;
                }
                nums[n] =
                    crate::text::parse_f32(t).ok_or_else(|| malformed(place(), format!("`{t}` is not a number")))?;
                n += 1;
            }
            Ok(n)
        };
        match keyword {
            "v" => {
                let n = parse_nums(rest, &mut nums)?;
                if n < 3 {
                    return Err(malformed(place(), format!("a vertex needs 3 coordinates, found {n}")));
                }
                let p = Vec3::new(nums[0], nums[1], nums[2]);
                if !p.is_finite() {
                    return Err(malformed(
                        format!("line {line_no}, vertex {}", raw.positions.len()),
                        format!("non-finite position {p}"),
                    ));
                }
                raw.positions.push(p);
                if n >= 6 {
                    colored_lines += 1;
                    colors.push(Vec3::new(nums[3], nums[4], nums[5]));
                } else {
                    colors.push(Vec3::ONE);
                }
            }
            "vt" => {
                let n = parse_nums(rest, &mut nums)?;
                if n < 1 {
                    return Err(malformed(place(), "a texture coordinate needs at least u"));
                }
                texcoords.push(Vec2::new(nums[0], if n > 1 { nums[1] } else { 0.0 }));
            }
            "vn" => {
                let n = parse_nums(rest, &mut nums)?;
                if n < 3 {
                    return Err(malformed(place(), format!("a normal needs 3 coordinates, found {n}")));
                }
                normals.push(Vec3::new(nums[0], nums[1], nums[2]));
            }
            "f" | "fo" => {
                polygon.clear();
                let first_corner = corners.len();
                for t in rest.split_whitespace() {
                    let mut parts = t.split('/');
                    let bad = |m: String| malformed(format!("line {line_no}, face {face_no}"), m);
                    let v = resolve(parts.next().unwrap_or(""), raw.positions.len()).map_err(bad)?;
                    let vt = match parts.next() {
                        None | Some("") => NONE,
                        Some(s) => resolve(s, texcoords.len()).map_err(bad)?,
                    };
                    let vn = match parts.next() {
                        None | Some("") => NONE,
                        Some(s) => resolve(s, normals.len()).map_err(bad)?,
                    };
                    polygon.push(v);
                    corners.push([v, vt, vn]);
                    corner_lines.push(line_no as u32);
                }
                if polygon.len() < 3 {
                    return Err(malformed(
                        format!("line {line_no}, face {face_no}"),
                        format!("a face needs at least 3 vertices, this one has {}", polygon.len()),
                    ));
                }
                debug_assert_eq!(corners.len() - first_corner, polygon.len());
                fan(&polygon, &mut raw.triangles);
                face_no += 1;
            }
            "l" => lines_skipped += 1,
            "p" => points_skipped += 1,
            "mtllib" => mtllibs.push((line_no, rest.trim().to_owned())),
            "o" | "g" | "s" | "usemtl" | "mg" | "usemap" | "maplib" | "vp" => {}
            other => {
                if unknown.len() < 5 && !unknown.iter().any(|u| u == other) {
                    unknown.push(other.to_owned());
                }
            }
        }
    }

    let nv = raw.positions.len();
    // Forward references are legal in positive form; check every corner now.
    for (k, c) in corners.iter().enumerate() {
        let line = corner_lines[k];
        if c[0] as usize >= nv {
            return Err(malformed(
                format!("line {line}"),
                format!("vertex index {} out of range ({nv} vertices)", c[0] + 1),
            ));
        }
        if c[1] != NONE && c[1] as usize >= texcoords.len() {
            return Err(malformed(
                format!("line {line}"),
                format!(
                    "texture coordinate index {} out of range ({} given)",
                    c[1] + 1,
                    texcoords.len()
                ),
            ));
        }
        if c[2] != NONE && c[2] as usize >= normals.len() {
            return Err(malformed(
                format!("line {line}"),
                format!("normal index {} out of range ({} given)", c[2] + 1, normals.len()),
            ));
        }
    }
    if nv > 0 && raw.triangles.is_empty() {
        return Err(malformed(
            "faces",
            format!("{nv} vertices and no faces: this is a point cloud or a curve, not a mesh"),
        ));
    }

    raw.uvs = per_vertex(&corners, 1, nv, &texcoords, "texture coordinates", &mut raw.warnings);
    raw.normals = per_vertex(&corners, 2, nv, &normals, "normals", &mut raw.warnings);
    if colored_lines == nv && nv > 0 {
        let scale = if colors.iter().any(|c| c.max_element() > 1.0) {
            1.0 / 255.0
        } else {
            1.0
        };
        raw.colors = Some(colors.into_iter().map(|c| c * scale).collect());
    } else if colored_lines > 0 {
        raw.warnings.push(format!(
            "vertex colours on {colored_lines} of {nv} vertices only; dropped"
        ));
    }
    if lines_skipped + points_skipped > 0 {
        raw.warnings.push(format!(
            "{lines_skipped} line and {points_skipped} point elements skipped"
        ));
    }
    if !unknown.is_empty() {
        raw.warnings
            .push(format!("statements not read: {}", unknown.join(", ")));
    }
    for (line, lib) in mtllibs {
        match texture_from_mtl(model_dir, &lib, line) {
            Ok(Some(t)) if raw.texture.is_none() => raw.texture = Some(t),
            Ok(_) => {}
            Err(w) => raw.warnings.push(w),
        }
    }
    Ok(raw)
}

/// Keeps an attribute when every vertex that faces use has exactly one value for it; when
/// corners disagree (texture seams, hard edges) the attribute is dropped with a warning rather
/// than splitting vertices.
fn per_vertex<T: Copy + Default>(
    corners: &[[u32; 3]],
    slot: usize,
    nv: usize,
    values: &[T],
    what: &str,
    warnings: &mut Vec<String>,
) -> Option<Vec<T>> {
    if values.is_empty() || corners.iter().all(|c| c[slot] == NONE) {
        return None;
    }
    let mut chosen = vec![NONE; nv];
    let (mut conflicts, mut missing) = (0usize, 0usize);
    for c in corners {
        let (v, a) = (c[0] as usize, c[slot]);
        if a == NONE {
            missing += 1;
        } else if chosen[v] == NONE {
            chosen[v] = a;
        } else if chosen[v] != a {
            conflicts += 1;
        }
    }
    if conflicts > 0 || missing > 0 {
        warnings.push(format!(
            "{what} differ per face corner ({conflicts} conflicting, {missing} missing corners); \
             dropped so that vertices stay as in the file"
        ));
        return None;
    }
    // A vertex no face uses has no corner to say; when the file lists exactly one value per
    // vertex (as sample and most exporters write), it is that vertex's value.
    let one_per_vertex = values.len() == nv;
    Some(
        chosen
            .iter()
            .enumerate()
            .map(|(v, &a)| match a {
                NONE if one_per_vertex => values[v],
                NONE => T::default(),
                a => values[a as usize],
            })
            .collect(),
    )
}

fn texture_from_mtl(model_dir: &Path, lib: &str, line: usize) -> Result<Option<std::path::PathBuf>, String> {
    let place = format!("line {line}: mtllib");
    let path = confine(model_dir, lib, &place).map_err(|e| format!("{}", e.at(Path::new(lib))))?;
    if !path.exists() {
        return Err(format!("material library `{lib}` (line {line}) not found"));
    }
    // A regular file only: a FIFO named as the library would block the read forever.
    let bytes =
        crate::text::read_regular_file(&path).map_err(|e| format!("material library `{lib}` (line {line}): {e}"))?;
    let (materials, _) = tobj::load_mtl_buf(&mut std::io::Cursor::new(bytes))
        .map_err(|e| format!("material library `{lib}` (line {line}): {e}"))?;
    let mtl_dir = path.parent().unwrap_or(model_dir);
    for m in materials {
        if let Some(tex) = m.diffuse_texture {
            let tex = tex.trim().replace('\\', "/");
            return match confine(mtl_dir, &tex, "map_Kd") {
                Ok(p) if p.exists() => Ok(Some(p)),
                Ok(_) => Err(format!("texture `{tex}` named in `{lib}` not found")),
                Err(e) => Err(format!("{}", e.at(&path))),
            };
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices() {
        assert_eq!(resolve("1", 0), Ok(0));
        assert_eq!(resolve("-1", 3), Ok(2));
        assert!(resolve("0", 3).is_err());
        assert!(resolve("-4", 3).is_err());
        assert!(resolve("x", 3).is_err());
    }

    #[test]
    fn keeps_vertex_count_and_per_vertex_uvs() {
        let src = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nvt 0 0\nvt 1 0\nvt 0 1\ng a\nf 1/1 2/2 3/3\n";
        let raw = read(src, Path::new("."), &|_| {}).unwrap();
        assert_eq!(raw.positions.len(), 4, "the unused vertex is kept");
        assert_eq!(raw.uvs.unwrap()[1], Vec2::new(1.0, 0.0));
        let seam = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\nf 1/2 3/3 2/2\n";
        let raw = read(seam, Path::new("."), &|_| {}).unwrap();
        assert!(raw.uvs.is_none());
        assert_eq!(raw.warnings.len(), 1);
    }

    #[test]
    fn refuses() {
        for (src, want) in [
            (&b"v 0 0 0\nv 1 0 0\nf 1 2\n"[..], "line 3, face 0"),
            (b"v 0 0 0\nf 1 2 9\n", "line 2"),
            (b"v 0 0 nan\n", "line 1, vertex 0"),
            (b"v 0 0 0\nv 1 1 1\nv 2 2 2\n", "faces"),
        ] {
            let Err(crate::error::Problem::Malformed { place, .. }) = read(src, Path::new("."), &|_| {}) else {
                panic!("accepted {:?}", std::str::from_utf8(src));
            };
            assert_eq!(place, want);
        }
    }
}
