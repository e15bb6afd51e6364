//! STL, binary and ascii. Binary is recognised by its size (84 + 50 bytes per triangle),
//! whatever its 80-byte header says, so a binary file whose header starts with `solid` is
//! read correctly. STL stores triangle soup; corners are welded by exact position so that the
//! result is an indexed mesh (this is the format's only notion of a vertex).

use std::collections::HashMap;

use glam::Vec3;

use crate::Format;
use crate::error::{Parse, malformed};
use crate::raw::RawMesh;

#[derive(Default)]
struct Welder {
    index: HashMap<[u32; 3], u32>,
    positions: Vec<Vec3>,
}

impl Welder {
    fn vertex(&mut self, p: Vec3) -> u32 {
        let key = sample_mesh::position_key(p);
        let next = self.positions.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.positions.push(p);
            next
        })
    }
}

pub(crate) fn read(bytes: &[u8]) -> Parse<RawMesh> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if 84 + 50 * n == bytes.len() {
            return read_binary(bytes, n);
        }
    }
    let head = crate::text::strip_utf8_bom(bytes);
    let looks_ascii = head
        .iter()
        .position(|c| !c.is_ascii_whitespace())
        .is_some_and(|i| head[i..].starts_with(b"solid"));
    if looks_ascii {
        return read_ascii(&crate::text::decode(bytes));
    }
    if bytes.len() < 84 {
        return Err(malformed(
            "header",
            format!("{} bytes is too short for a binary STL (84-byte header)", bytes.len()),
        ));
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    Err(malformed(
        "header",
        format!(
            "binary STL claims {n} triangles ({} bytes) but the file has {} bytes",
            84 + 50 * n,
            bytes.len()
        ),
    ))
}

fn read_binary(bytes: &[u8], n: usize) -> Parse<RawMesh> {
    let mut w = Welder::default();
    let mut raw = RawMesh {
        format: Some(Format::StlBinary),
        ..RawMesh::default()
    };
    raw.triangles.reserve(n);
    for (f, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let mut tri = [0u32; 3];
        for (k, corner) in tri.iter_mut().enumerate() {
            let o = 12 + 12 * k;
            let c = |i: usize| f32::from_le_bytes(rec[o + 4 * i..o + 4 * i + 4].try_into().expect("4 bytes"));
            let p = Vec3::new(c(0), c(1), c(2));
            if !p.is_finite() {
                return Err(malformed(
                    format!("facet {f}"),
                    format!("corner {k} has a non-finite position {p}"),
                ));
            }
            *corner = w.vertex(p);
        }
        raw.triangles.push(tri);
    }
    raw.positions = w.positions;
    Ok(raw)
}

fn read_ascii(text: &str) -> Parse<RawMesh> {
    let mut w = Welder::default();
    let mut raw = RawMesh {
        format: Some(Format::StlAscii),
        ..RawMesh::default()
    };
    let mut corners: Vec<u32> = Vec::with_capacity(3);
    let mut facet = 0usize;
    let mut in_loop = false;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let mut t = line.split_whitespace();
        match t.next() {
            Some("vertex") => {
                if !in_loop {
                    return Err(malformed(format!("line {line_no}"), "`vertex` outside `outer loop`"));
                }
                let mut c = [0f32; 3];
                for x in &mut c {
                    let tok = t
                        .next()
                        .ok_or_else(|| malformed(format!("line {line_no}"), "a vertex needs three coordinates"))?;
                    *x = crate::text::parse_f32(tok)
                        .ok_or_else(|| malformed(format!("line {line_no}"), format!("`{tok}` is not a number")))?;
                }
                let p = Vec3::from_array(c);
                if !p.is_finite() {
                    return Err(malformed(format!("line {line_no}"), format!("non-finite vertex {p}")));
                }
                corners.push(w.vertex(p));
            }
            Some("outer") => {
                in_loop = true;
                corners.clear();
            }
            Some("endloop") => {
                if corners.len() != 3 {
                    return Err(malformed(
                        format!("line {line_no}, facet {facet}"),
                        format!("a facet needs 3 vertices, this one has {}", corners.len()),
                    ));
                }
                raw.triangles.push([corners[0], corners[1], corners[2]]);
                in_loop = false;
            }
            Some("endfacet") => facet += 1,
            Some("solid" | "endsolid" | "facet") | None => {}
            Some(other) => {
                return Err(malformed(
                    format!("line {line_no}"),
                    format!("unexpected `{other}` in an ascii STL"),
                ));
            }
        }
    }
    if in_loop {
        return Err(malformed(format!("facet {facet}"), "the file ends inside a facet"));
    }
    raw.positions = w.positions;
    Ok(raw)
}
