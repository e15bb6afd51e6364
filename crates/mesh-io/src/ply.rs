//! PLY: the header is parsed by `ply-rs-bw` (the maintained, fuzzed fork of `ply-rs`); the
//! payload by a reader of ours that maps each property straight to its role (position,
//! normal, colour, UV, face indices, strip, named field, skipped) and checks every element
//! count against the bytes that are really there before reserving anything. That keeps a
//! binary PLY at memory speed and a lying header from allocating gigabytes.

use std::collections::BTreeMap;

use glam::{Vec2, Vec3};
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{DefaultElement, ElementDef, Encoding, PropertyType, ScalarType};

use crate::Format;
use crate::error::{Parse, malformed};
use crate::format::PlyEncoding;
use crate::raw::{RawMesh, fan, strip};

/// What a property is used for.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Role {
    Position(usize),
    Normal(usize),
    /// Colour channel, with the divisor that maps the stored type to [0, 1].
    Color(usize, f32),
    Uv(usize),
    /// A named per-vertex scalar field, by slot.
    Field(usize),
    FaceIndices,
    Strip,
    Skip,
}

struct Prop {
    ty: PropertyType,
    role: Role,
}

fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

fn color_divisor(t: &ScalarType) -> f32 {
    match t {
        ScalarType::UChar | ScalarType::Char => 255.0,
        ScalarType::UShort | ScalarType::Short => 65535.0,
        _ => 1.0,
    }
}

/// Where values come from: binary little/big endian or ascii tokens.
trait Values {
    /// Called before each element (ascii: moves to the element's line).
    fn begin_element(&mut self) -> Result<(), String> {
        Ok(())
    }
    /// Called after each element (ascii: notes values left over on the line).
    fn end_element(&mut self) {}
    fn scalar(&mut self, t: &ScalarType) -> Result<f64, String>;
    fn remaining(&self) -> usize;
    fn place(&self, element: &str, index: usize) -> String;
}

struct Binary<'a, const BIG: bool> {
    bytes: &'a [u8],
    pos: usize,
}

impl<const BIG: bool> Binary<'_, BIG> {
    #[inline]
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let end = self.pos + N;
        let Some(s) = self.bytes.get(self.pos..end) else {
            return Err("the file ends in the middle of the data".into());
        };
        self.pos = end;
        let mut a: [u8; N] = s.try_into().expect("slice of length N");
        if BIG {
            a.reverse();
        }
        Ok(a)
    }
}

impl<const BIG: bool> Values for Binary<'_, BIG> {
    #[inline]
    fn scalar(&mut self, t: &ScalarType) -> Result<f64, String> {
        Ok(match t {
            ScalarType::Char => f64::from(i8::from_le_bytes(self.take()?)),
            ScalarType::UChar => f64::from(u8::from_le_bytes(self.take()?)),
            ScalarType::Short => f64::from(i16::from_le_bytes(self.take()?)),
            ScalarType::UShort => f64::from(u16::from_le_bytes(self.take()?)),
            ScalarType::Int => f64::from(i32::from_le_bytes(self.take()?)),
            ScalarType::UInt => f64::from(u32::from_le_bytes(self.take()?)),
            ScalarType::Float => f64::from(f32::from_le_bytes(self.take()?)),
            ScalarType::Double => f64::from_le_bytes(self.take()?),
        })
    }
    fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }
    fn place(&self, element: &str, index: usize) -> String {
        format!("element {element} {index} (byte {})", self.pos)
    }
}

/// Ascii payload, one element per line as the format says. Values left over at the end of a
/// line are ignored (and counted): some writers emit more than their header declares.
struct Ascii<'a> {
    bytes: &'a [u8],
    pos: usize,
    line_end: usize,
    line: usize,
    lines_with_extra_values: usize,
}

impl Ascii<'_> {
    fn token(&mut self) -> Option<&[u8]> {
        while self.pos < self.line_end && self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < self.line_end && !self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        (start < self.pos).then(|| &self.bytes[start..self.pos])
    }
}

impl Values for Ascii<'_> {
    fn begin_element(&mut self) -> Result<(), String> {
        loop {
            if self.pos >= self.bytes.len() {
                return Err("the file ends before all elements the header declares".into());
            }
            self.line_end = self.bytes[self.pos..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(self.bytes.len(), |e| self.pos + e);
            if self.bytes[self.pos..self.line_end].iter().all(u8::is_ascii_whitespace) {
                self.pos = self.line_end + 1;
                self.line += 1;
                continue;
            }
            return Ok(());
        }
    }
    fn end_element(&mut self) {
        if self.token().is_some() {
            self.lines_with_extra_values += 1;
        }
        self.pos = self.line_end + 1;
        self.line += 1;
    }
    fn scalar(&mut self, t: &ScalarType) -> Result<f64, String> {
        let Some(token) = self.token() else {
            return Err("fewer values on this line than the header declares".into());
        };
        let token = std::str::from_utf8(token).unwrap_or("");
        let value = match t {
            ScalarType::Float | ScalarType::Double => token.parse::<f64>().ok(),
            _ => token.parse::<i64>().ok().map(|v| v as f64),
        };
        value.ok_or_else(|| format!("`{token}` is not a valid {t:?}"))
    }
    fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }
    fn place(&self, element: &str, index: usize) -> String {
        format!("line {}, element {element} {index}", self.line)
    }
}

/// Longest header accepted: real ones are a few hundred bytes.
const MAX_HEADER_BYTES: usize = 1 << 20;

/// Reads the header lines up to `end_header`, turning stray lines (Blender 2.4 wrote its
/// banner without `comment`) into comments so that the strict header grammar accepts them.
/// Returns the cleaned header, the payload offset, the header's line count and warnings.
fn split_header(bytes: &[u8]) -> Parse<(String, usize, usize, Vec<String>)> {
    let mut clean = String::new();
    let mut pos = 0;
    let mut lines = 0;
    let mut warnings = Vec::new();
    // The property names of the element being declared.
    let mut properties: Vec<String> = Vec::new();
    loop {
        if pos > MAX_HEADER_BYTES {
            return Err(malformed("header", "no `end_header` in the first MiB"));
        }
        let Some(end) = bytes[pos..].iter().position(|&c| c == b'\n') else {
            return Err(malformed("header", "the file ends before `end_header`"));
        };
        let line = String::from_utf8_lossy(&bytes[pos..pos + end]);
        let line = line.trim();
        pos += end + 1;
        lines += 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        let keyword = words.first().copied().unwrap_or("");
        let place = || format!("header line {lines}");
        match keyword {
            "format" if words.get(2).is_some_and(|v| !matches!(*v, "1.0" | "1")) => {
                return Err(malformed(
                    place(),
                    format!("format version `{}`: only PLY 1.0 is defined", words[2]),
                ));
            }
            "element" => properties.clear(),
            // `property list <count> <item> <name>` or `property <type> <name>`: the name last.
            "property" if words.len() >= 3 => {
                let name = words[words.len() - 1].to_owned();
                if properties.contains(&name) {
                    return Err(malformed(place(), format!("property `{name}` is declared twice")));
                }
                properties.push(name);
            }
            _ => {}
        }
        match keyword {
            "" => continue,
            "ply" | "format" | "element" | "property" | "end_header" | "comment" | "obj_info" => {
                clean.push_str(line);
            }
            _ => {
                warnings.push(format!("header line {lines} is not a PLY statement; read as a comment"));
                clean.push_str("comment ");
                clean.push_str(line);
            }
        }
        clean.push('\n');
        if keyword == "end_header" {
            return Ok((clean, pos, lines, warnings));
        }
    }
}

pub(crate) fn read(bytes: &[u8]) -> Parse<RawMesh> {
    let (clean, payload_at, header_lines, warnings) = split_header(crate::text::strip_utf8_bom(bytes))?;
    let payload_at = payload_at + (bytes.len() - crate::text::strip_utf8_bom(bytes).len());
    let header = Parser::<DefaultElement>::new()
        .read_header(&mut Reader::new(clean.as_bytes()))
        .map_err(|e| match e.line() {
            Some(line) => malformed(format!("header line {line}"), e),
            None => malformed("header", e),
        })?;
    let rest = &bytes[payload_at..];
    let (encoding, mut raw) = match header.encoding {
        Encoding::Ascii => {
            let mut v = Ascii {
                bytes: rest,
                pos: 0,
                line_end: 0,
                line: header_lines + 1,
                lines_with_extra_values: 0,
            };
            let mut raw = read_payload(&header.elements, &mut v, true)?;
            if v.lines_with_extra_values > 0 {
                raw.warnings.push(format!(
                    "{} lines have more values than the header declares; the extra values were ignored",
                    v.lines_with_extra_values
                ));
            }
            (PlyEncoding::Ascii, raw)
        }
        Encoding::BinaryLittleEndian => (
            PlyEncoding::BinaryLittleEndian,
            read_payload(&header.elements, &mut Binary::<false> { bytes: rest, pos: 0 }, false)?,
        ),
        Encoding::BinaryBigEndian => (
            PlyEncoding::BinaryBigEndian,
            read_payload(&header.elements, &mut Binary::<true> { bytes: rest, pos: 0 }, false)?,
        ),
    };
    raw.warnings.splice(0..0, warnings);
    raw.format = Some(Format::Ply(encoding));
    Ok(raw)
}

fn role_of(name: &str, ty: &PropertyType, fields: &mut Vec<String>) -> Role {
    let PropertyType::Scalar(s) = ty else {
        return Role::Skip;
    };
    match name {
        "x" => Role::Position(0),
        "y" => Role::Position(1),
        "z" => Role::Position(2),
        "nx" => Role::Normal(0),
        "ny" => Role::Normal(1),
        "nz" => Role::Normal(2),
        "red" | "r" | "diffuse_red" => Role::Color(0, color_divisor(s)),
        "green" | "g" | "diffuse_green" => Role::Color(1, color_divisor(s)),
        "blue" | "b" | "diffuse_blue" => Role::Color(2, color_divisor(s)),
        "alpha" | "a" | "diffuse_alpha" => Role::Skip,
        "u" | "s" | "texture_u" | "texture_s" => Role::Uv(0),
        "v" | "t" | "texture_v" | "texture_t" => Role::Uv(1),
        other => {
            fields.push(other.to_owned());
            Role::Field(fields.len() - 1)
        }
    }
}

/// Minimum bytes one element takes in the payload, so a count can be checked against the file.
fn min_element_bytes(def: &ElementDef, ascii: bool) -> usize {
    let per = |t: &PropertyType| match t {
        PropertyType::Scalar(s) => {
            if ascii {
                2
            } else {
                scalar_size(s)
            }
        }
        PropertyType::List(c, _) => {
            if ascii {
                2
            } else {
                scalar_size(c)
            }
        }
    };
    def.properties.values().map(|p| per(&p.data_type)).sum::<usize>().max(1)
}

fn read_payload<V: Values>(
    elements: &ply_rs_bw::ply::KeyMap<ElementDef>,
    values: &mut V,
    ascii: bool,
) -> Parse<RawMesh> {
    let mut raw = RawMesh::default();
    let mut vertex_count: Option<usize> = None;
    let mut saw_faces = false;
    let mut list = Vec::<f64>::new();
    let mut polygon = Vec::<u32>::new();

    for (name, def) in elements {
        let min = min_element_bytes(def, ascii);
        let at_most = values.remaining() / min;
        if def.count > at_most {
            return Err(malformed(
                format!("element {name}"),
                format!(
                    "the header claims {} elements but the rest of the file holds at most {at_most}",
                    def.count
                ),
            ));
        }
        let is_vertex = name == "vertex";
        let is_face = name == "face";
        let is_strips = name == "tristrips";
        let mut field_names = Vec::new();
        let props: Vec<Prop> = def
            .properties
            .iter()
            .map(|(pname, p)| {
                let role = if is_vertex {
                    role_of(pname, &p.data_type, &mut field_names)
                } else if (is_face || is_strips)
                    && matches!(p.data_type, PropertyType::List(..))
                    && (pname == "vertex_indices" || pname == "vertex_index")
                {
                    if is_face { Role::FaceIndices } else { Role::Strip }
                } else {
                    Role::Skip
                };
                Prop {
                    ty: p.data_type.clone(),
                    role,
                }
            })
            .collect();

        if is_vertex {
            let has = |f: fn(&Role) -> bool| props.iter().any(|p| f(&p.role));
            for axis in 0..3 {
                if !props.iter().any(|p| p.role == Role::Position(axis)) {
                    return Err(malformed(
                        "element vertex",
                        format!("no `{}` property", ["x", "y", "z"][axis]),
                    ));
                }
            }
            let n = def.count;
            raw.positions = Vec::with_capacity(n);
            let (want_n, want_c, want_uv) = (
                has(|r| matches!(r, Role::Normal(_))),
                has(|r| matches!(r, Role::Color(..))),
                has(|r| matches!(r, Role::Uv(_))),
            );
            let mut normals = Vec::with_capacity(if want_n { n } else { 0 });
            let mut colors = Vec::with_capacity(if want_c { n } else { 0 });
            let mut uvs = Vec::with_capacity(if want_uv { n } else { 0 });
            let mut fields: Vec<Vec<f32>> = field_names.iter().map(|_| Vec::with_capacity(n)).collect();
            for i in 0..n {
                values
                    .begin_element()
                    .map_err(|m| malformed(values.place(name, i), m))?;
                let (mut p, mut nn, mut c, mut uv) = ([0f32; 3], [0f32; 3], [1f32; 3], [0f32; 2]);
                for prop in &props {
                    match (&prop.ty, prop.role) {
                        (PropertyType::Scalar(t), role) => {
                            let x = values.scalar(t).map_err(|m| malformed(values.place(name, i), m))?;
                            match role {
                                Role::Position(a) => p[a] = x as f32,
                                Role::Normal(a) => nn[a] = x as f32,
                                Role::Color(a, d) => c[a] = x as f32 / d,
                                Role::Uv(a) => uv[a] = x as f32,
                                Role::Field(k) => fields[k].push(x as f32),
                                _ => {}
                            }
                        }
                        (PropertyType::List(ct, et), _) => {
                            skip_list(values, ct, et, &mut list).map_err(|m| malformed(values.place(name, i), m))?;
                        }
                    }
                }
                values.end_element();
                raw.positions.push(Vec3::from_array(p));
                if want_n {
                    normals.push(Vec3::from_array(nn));
                }
                if want_c {
                    colors.push(Vec3::from_array(c));
                }
                if want_uv {
                    uvs.push(Vec2::from_array(uv));
                }
            }
            raw.normals = want_n.then_some(normals);
            raw.colors = want_c.then_some(colors);
            raw.uvs = want_uv.then_some(uvs);
            raw.fields = field_names.into_iter().zip(fields).collect::<BTreeMap<_, _>>();
            vertex_count = Some(n);
            continue;
        }

        let wants_indices = props.iter().any(|p| matches!(p.role, Role::FaceIndices | Role::Strip));
        if wants_indices {
            saw_faces = true;
            raw.triangles.reserve(def.count.min(values.remaining() / min));
        }
        let nv = vertex_count.unwrap_or(0);
        for i in 0..def.count {
            values
                .begin_element()
                .map_err(|m| malformed(values.place(name, i), m))?;
            for prop in &props {
                match &prop.ty {
                    PropertyType::Scalar(t) => {
                        values.scalar(t).map_err(|m| malformed(values.place(name, i), m))?;
                    }
                    PropertyType::List(ct, et) => {
                        skip_list(values, ct, et, &mut list).map_err(|m| malformed(values.place(name, i), m))?;
                        if !matches!(prop.role, Role::FaceIndices | Role::Strip) {
                            continue;
                        }
                        if vertex_count.is_none() {
                            return Err(malformed(
                                format!("element {name}"),
                                "faces come before the vertex element",
                            ));
                        }
                        let restart = prop.role == Role::Strip;
                        polygon.clear();
                        for &x in &list {
                            if restart && x == -1.0 {
                                polygon.push(u32::MAX);
                                continue;
                            }
                            if x < 0.0 || x >= nv as f64 || x.fract() != 0.0 {
                                let what = if is_face { "face" } else { "strip" };
                                return Err(malformed(
                                    format!("{what} {i}"),
                                    format!("vertex index {x} out of range ({nv} vertices)"),
                                ));
                            }
                            polygon.push(x as u32);
                        }
                        if restart {
                            strip(&polygon, Some(u32::MAX), &mut raw.triangles);
                        } else if polygon.len() < 3 {
                            return Err(malformed(
                                format!("face {i}"),
                                format!("a face needs at least 3 vertices, this one has {}", polygon.len()),
                            ));
                        } else {
                            fan(&polygon, &mut raw.triangles);
                        }
                    }
                }
            }
            values.end_element();
        }
    }
    let Some(nv) = vertex_count else {
        return Err(malformed("header", "no `vertex` element"));
    };
    if nv > 0 && (!saw_faces || raw.triangles.is_empty()) {
        return Err(malformed(
            "element face",
            format!("{nv} vertices and no faces: this is a point cloud, not a mesh"),
        ));
    }
    Ok(raw)
}

fn skip_list<V: Values>(values: &mut V, ct: &ScalarType, et: &ScalarType, out: &mut Vec<f64>) -> Result<(), String> {
    let n = values.scalar(ct)?;
    if n < 0.0 || n.fract() != 0.0 {
        return Err(format!("list length {n} is not a count"));
    }
    let n = n as usize;
    if n > values.remaining() {
        return Err(format!("list of {n} values runs past the end of the file"));
    }
    out.clear();
    for _ in 0..n {
        out.push(values.scalar(et)?);
    }
    Ok(())
}
