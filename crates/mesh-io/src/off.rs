//! OFF, ascii (`OFF`, `COFF`, `NOFF`, `CNOFF`, `STOFF`, counts on the keyword line or the
//! next) and binary (`OFF BINARY`, big-endian, with or without the per-face colour count
//! that Geomview writes and most other tools leave out).

use glam::{Vec2, Vec3};

use crate::Format;
use crate::error::{Parse, malformed, unsupported};
use crate::raw::{RawMesh, fan};

struct Keyword {
    normals: bool,
    colors: bool,
    texcoords: bool,
    binary: bool,
}

fn keyword(word: &str) -> Option<Keyword> {
    let prefix = word.strip_suffix("OFF")?;
    let (mut st, mut c, mut n) = (false, false, false);
    let mut rest = prefix;
    if let Some(r) = rest.strip_prefix("ST") {
        st = true;
        rest = r;
    }
    if let Some(r) = rest.strip_prefix('C') {
        c = true;
        rest = r;
    }
    if let Some(r) = rest.strip_prefix('N') {
        n = true;
        rest = r;
    }
    if !rest.is_empty() {
        // 4OFF and nOFF describe higher-dimensional points, which are not surfaces in 3D.
        return None;
    }
    Some(Keyword {
        normals: n,
        colors: c,
        texcoords: st,
        binary: false,
    })
}

/// Non-empty lines with comments removed, numbered from 1.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.split('#').next().unwrap_or("").trim();
        (!l.is_empty()).then_some((i + 1, l))
    })
}

pub(crate) fn read(bytes: &[u8]) -> Parse<RawMesh> {
    // The keyword line decides between binary and ascii; find it without decoding the body.
    let head_end = bytes
        .iter()
        .take(4096)
        .position(|&c| c == b'\n')
        .unwrap_or(bytes.len().min(4096));
    let first = String::from_utf8_lossy(crate::text::strip_utf8_bom(&bytes[..head_end]));
    let first_tokens: Vec<&str> = first.split_whitespace().collect();
    if first_tokens.get(1) == Some(&"BINARY") {
        let kw = first_tokens
            .first()
            .and_then(|w| keyword(w))
            .ok_or_else(|| malformed("line 1", "not an OFF keyword"))?;
        let body = bytes.get(head_end + 1..).unwrap_or(&[]);
        let kw = Keyword { binary: true, ..kw };
        let mut raw = match read_binary(body, &kw, false) {
            Ok(raw) => raw,
            Err(big) => read_binary(body, &kw, true).map_err(|_| big)?,
        };
        raw.format = Some(Format::OffBinary);
        return Ok(raw);
    }
    let text = crate::text::decode(bytes);
    read_ascii(&text)
}

fn read_ascii(text: &str) -> Parse<RawMesh> {
    let mut lines = content_lines(text);
    let (line_no, first) = lines.next().ok_or_else(|| malformed("line 1", "empty file"))?;
    let mut tokens = first.split_whitespace();
    let word = tokens.next().unwrap_or("");
    let kw = keyword(word).ok_or_else(|| {
        if word.ends_with("OFF") {
            unsupported(format!("`{word}`: only 3D OFF variants are read"))
        } else {
            malformed(
                format!("line {line_no}"),
                format!("expected an OFF keyword, found `{word}`"),
            )
        }
    })?;
    let mut counts: Vec<&str> = tokens.collect();
    let mut count_line = line_no;
    while counts.len() < 2 {
        let (n, l) = lines
            .next()
            .ok_or_else(|| malformed(format!("line {count_line}"), "missing vertex and face counts"))?;
        count_line = n;
        counts.extend(l.split_whitespace());
    }
    let parse_count = |s: &str| {
        s.parse::<u64>()
            .map_err(|_| malformed(format!("line {count_line}"), format!("`{s}` is not a count")))
    };
    let nv = parse_count(counts[0])?;
    let nf = parse_count(counts[1])?;
    // Every vertex takes at least "0 0 0\n" and every face "3 0 0 0\n": a header that claims
    // more than the file can hold is refused before anything is reserved.
    if nv.saturating_mul(6).saturating_add(nf.saturating_mul(8)) > text.len() as u64 {
        return Err(malformed(
            format!("line {count_line}"),
            format!(
                "the header claims {nv} vertices and {nf} faces, more than a file of {} bytes can hold",
                text.len()
            ),
        ));
    }
    let (nv, nf) = (nv as usize, nf as usize);
    let mut raw = RawMesh::default();
    raw.positions.reserve(nv);
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut uvs = Vec::new();
    let mut color_max = 0f32;
    let mut nums = Vec::<f32>::with_capacity(16);
    for v in 0..nv {
        let (n, l) = lines.next().ok_or_else(|| {
            malformed(
                format!("vertex {v}"),
                format!("the file ends after {v} of {nv} vertices"),
            )
        })?;
        nums.clear();
        for t in l.split_whitespace() {
            nums.push(
                crate::text::parse_f32(t)
                    .ok_or_else(|| malformed(format!("line {n}"), format!("`{t}` is not a number")))?,
            );
        }
        let need = 3 + 3 * kw.normals as usize;
        if nums.len() < need {
            return Err(malformed(
                format!("line {n}"),
                format!("vertex {v} has {} numbers, needs {need}", nums.len()),
            ));
        }
        raw.positions.push(Vec3::new(nums[0], nums[1], nums[2]));
        let mut k = 3;
        if kw.normals {
            normals.push(Vec3::new(nums[3], nums[4], nums[5]));
            k = 6;
        }
        if kw.colors {
            let c = Vec3::new(
                nums.get(k).copied().unwrap_or(1.0),
                nums.get(k + 1).copied().unwrap_or(1.0),
                nums.get(k + 2).copied().unwrap_or(1.0),
            );
            color_max = color_max.max(c.max_element());
            colors.push(c);
            k += if nums.len() >= k + 4 && kw.texcoords { 4 } else { 3 };
        }
        if kw.texcoords {
            uvs.push(Vec2::new(
                nums.get(k).copied().unwrap_or(0.0),
                nums.get(k + 1).copied().unwrap_or(0.0),
            ));
        }
    }
    let mut polygon = Vec::<u32>::new();
    raw.triangles.reserve(nf);
    for f in 0..nf {
        let (n, l) = lines
            .next()
            .ok_or_else(|| malformed(format!("face {f}"), format!("the file ends after {f} of {nf} faces")))?;
        let mut it = l.split_whitespace();
        let count = it.next().and_then(|t| t.parse::<usize>().ok()).ok_or_else(|| {
            malformed(
                format!("line {n}"),
                format!("face {f} does not start with a vertex count"),
            )
        })?;
        if count < 3 {
            return Err(malformed(
                format!("line {n}, face {f}"),
                format!("a face needs at least 3 vertices, this one has {count}"),
            ));
        }
        polygon.clear();
        for _ in 0..count {
            let t = it.next().ok_or_else(|| {
                malformed(
                    format!("line {n}, face {f}"),
                    format!("fewer than the {count} indices announced"),
                )
            })?;
            let i = t
                .parse::<i64>()
                .map_err(|_| malformed(format!("line {n}, face {f}"), format!("`{t}` is not a vertex index")))?;
            if i < 0 || i as usize >= nv {
                return Err(malformed(
                    format!("line {n}, face {f}"),
                    format!("vertex index {i} out of range ({nv} vertices)"),
                ));
            }
            polygon.push(i as u32);
        }
        fan(&polygon, &mut raw.triangles);
    }
    if nv > 0 && nf == 0 {
        return Err(malformed(
            "header",
            format!("{nv} vertices and no faces: this is a point cloud, not a mesh"),
        ));
    }
    if kw.colors {
        if color_max > 1.0 {
            colors.iter_mut().for_each(|c| *c /= 255.0);
        }
        raw.colors = Some(colors);
    }
    raw.normals = kw.normals.then_some(normals);
    raw.uvs = kw.texcoords.then_some(uvs);
    Ok(raw)
}

/// Binary OFF is big-endian by Geomview's spec, but pmp and others write their machine's
/// (little-endian) order; both are tried.
struct BeReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    little: bool,
}

impl BeReader<'_> {
    fn word(&mut self) -> Option<[u8; 4]> {
        let w = self.bytes.get(self.pos..self.pos + 4)?;
        self.pos += 4;
        let mut w: [u8; 4] = w.try_into().expect("4 bytes");
        if self.little {
            w.reverse();
        }
        Some(w)
    }
    fn i32(&mut self) -> Option<i32> {
        self.word().map(i32::from_be_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.word().map(f32::from_be_bytes)
    }
}

fn read_binary(body: &[u8], kw: &Keyword, little: bool) -> Parse<RawMesh> {
    debug_assert!(kw.binary);
    let mut r = BeReader {
        bytes: body,
        pos: 0,
        little,
    };
    let header = |r: &mut BeReader| {
        r.i32()
            .ok_or_else(|| malformed("binary header", "the file ends inside the counts"))
    };
    let (nv, nf, _ne) = (header(&mut r)?, header(&mut r)?, header(&mut r)?);
    if nv < 0 || nf < 0 {
        return Err(malformed(
            "binary header",
            format!("negative counts {nv} vertices, {nf} faces"),
        ));
    }
    let (nv, nf) = (nv as usize, nf as usize);
    let per_vertex = 3 + 3 * kw.normals as usize + 4 * kw.colors as usize + 2 * kw.texcoords as usize;
    if (nv * per_vertex + nf * 4) * 4 > body.len() {
        return Err(malformed(
            "binary header",
            format!(
                "the header claims {nv} vertices and {nf} faces, more than a file of {} bytes can hold",
                body.len()
            ),
        ));
    }
    let mut raw = RawMesh::default();
    raw.positions.reserve(nv);
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut uvs = Vec::new();
    for v in 0..nv {
        let mut vals = [0f32; 12];
        for x in vals.iter_mut().take(per_vertex) {
            *x = r
                .f32()
                .ok_or_else(|| malformed(format!("vertex {v}"), "the file ends inside the vertices"))?;
        }
        raw.positions.push(Vec3::new(vals[0], vals[1], vals[2]));
        let mut k = 3;
        if kw.normals {
            normals.push(Vec3::new(vals[3], vals[4], vals[5]));
            k = 6;
        }
        if kw.colors {
            colors.push(Vec3::new(vals[k], vals[k + 1], vals[k + 2]));
            k += 4;
        }
        if kw.texcoords {
            uvs.push(Vec2::new(vals[k], vals[k + 1]));
        }
    }
    let faces_at = r.pos;
    // Geomview's spec has a colour count after each face's indices; pmp, CGAL and others
    // omit it. Try the spec first and take whichever reads the faces exactly.
    let with = read_binary_faces(body, faces_at, nf, nv, true, little);
    let triangles = match with {
        Ok((t, end)) if end == body.len() => t,
        _ => match read_binary_faces(body, faces_at, nf, nv, false, little) {
            Ok((t, _)) => t,
            Err(e) => return Err(with.err().unwrap_or(e)),
        },
    };
    raw.triangles = triangles;
    if nv > 0 && nf == 0 {
        return Err(malformed(
            "header",
            format!("{nv} vertices and no faces: this is a point cloud, not a mesh"),
        ));
    }
    raw.normals = kw.normals.then_some(normals);
    raw.colors = kw.colors.then_some(colors);
    raw.uvs = kw.texcoords.then_some(uvs);
    Ok(raw)
}

fn read_binary_faces(
    body: &[u8],
    at: usize,
    nf: usize,
    nv: usize,
    color_count: bool,
    little: bool,
) -> Parse<(Vec<[u32; 3]>, usize)> {
    let mut r = BeReader {
        bytes: body,
        pos: at,
        little,
    };
    let mut tris = Vec::with_capacity(nf);
    let mut polygon = Vec::new();
    let end = |f: usize| malformed(format!("face {f}"), "the file ends inside the faces");
    for f in 0..nf {
        let n = r.i32().ok_or_else(|| end(f))?;
        if !(3..=1 << 16).contains(&n) {
            return Err(malformed(format!("face {f}"), format!("a face with {n} vertices")));
        }
        polygon.clear();
        for _ in 0..n {
            let i = r.i32().ok_or_else(|| end(f))?;
            if i < 0 || i as usize >= nv {
                return Err(malformed(
                    format!("face {f}"),
                    format!("vertex index {i} out of range ({nv} vertices)"),
                ));
            }
            polygon.push(i as u32);
        }
        if color_count {
            let c = r.i32().ok_or_else(|| end(f))?;
            if !(0..=4).contains(&c) {
                return Err(malformed(format!("face {f}"), format!("colour count {c}")));
            }
            for _ in 0..c {
                r.f32().ok_or_else(|| end(f))?;
            }
        }
        fan(&polygon, &mut tris);
    }
    Ok((tris, r.pos))
}
