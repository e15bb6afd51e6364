//! glTF 2.0 and GLB through the `gltf` crate's JSON model (`gltf::json`), with our own GLB
//! container parsing and accessor reading.
//!
//! gltf 1.4.1 allocates what a GLB header claims, panics inside its validation on unresolved
//! indices, and reads accessors of the wrong component type or overrunning their buffer as
//! silent garbage or zero vertices. So: the GLB container is parsed here with every length
//! checked against the file; indices that its validation would dereference are checked
//! first, and its validation runs contained (`catch_unwind`) with every report refused; each
//! accessor's type, count, offsets and stride are checked against its buffer view and buffer
//! before a byte is read. Every triangle primitive of every node of the default scene is
//! merged with node transforms applied (instancing included); strips and fans are converted.

use std::collections::HashMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use base64::Engine as _;
use glam::{Mat3, Mat4, Quat, Vec2, Vec3};
use gltf::json::accessor::{ComponentType, GenericComponentType, Type};
use gltf::json::mesh::{Mode, Semantic};
use gltf::json::validation::{Checked, Validate};
use gltf::json::{self as js, Root};

use crate::Format;
use crate::confine::{confine, percent_decode};
use crate::error::{Parse, malformed, unsupported};
use crate::raw::{RawMesh, fan, strip};

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
/// Extensions that change how geometry is stored: a file requiring one cannot be read right.
const GEOMETRY_EXTENSIONS: &[&str] = &[
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_mesh_quantization",
];
/// Bound on node visits, against scenes that instance a subtree exponentially often.
const MAX_NODE_VISITS: usize = 1 << 20;
/// Bound on the merged mesh, against the same.
const MAX_OUTPUT_VERTICES: usize = 1 << 28;

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Splits a GLB into its JSON chunk and optional BIN chunk, checking every length.
fn glb_chunks(bytes: &[u8]) -> Parse<(&[u8], Option<&[u8]>)> {
    let version = u32_at(bytes, 4).ok_or_else(|| malformed("GLB header", "the file ends inside the 12-byte header"))?;
    if version != 2 {
        return Err(unsupported(format!("GLB version {version} (only glTF 2.0 is read)")));
    }
    let length =
        u32_at(bytes, 8).ok_or_else(|| malformed("GLB header", "the file ends inside the 12-byte header"))? as usize;
    if length > bytes.len() {
        return Err(malformed(
            "GLB header",
            format!("declares {length} bytes but the file has {}", bytes.len()),
        ));
    }
    if length < 20 {
        return Err(malformed(
            "GLB header",
            format!("declares {length} bytes, too few for a JSON chunk"),
        ));
    }
    let body = &bytes[..length];
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    let mut index = 0;
    while at < body.len() {
        let place = format!("GLB chunk {index}");
        let (Some(len), Some(kind)) = (u32_at(body, at), u32_at(body, at + 4)) else {
            return Err(malformed(place, "the file ends inside a chunk header"));
        };
        let start = at + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= body.len())
            .ok_or_else(|| malformed(&place, format!("chunk of {len} bytes runs past the end of the file")))?;
        match (index, kind) {
            (0, CHUNK_JSON) => json = Some(&body[start..end]),
            (0, _) => return Err(malformed(place, "the first chunk must be JSON")),
            (1, CHUNK_BIN) => bin = Some(&body[start..end]),
            (_, CHUNK_JSON | CHUNK_BIN) => return Err(malformed(place, "a second JSON or BIN chunk")),
            _ => {} // unknown chunk types are skipped, as the spec says
        }
        // Chunk lengths should be multiples of 4 but some writers leave the padding out; the
        // next chunk starts where this one's length says it ends.
        at = end;
        index += 1;
    }
    let json = json.ok_or_else(|| malformed("GLB", "no JSON chunk"))?;
    if json.is_empty() {
        return Err(malformed("GLB chunk 0", "empty JSON chunk"));
    }
    Ok((json, bin))
}

pub(crate) fn read(bytes: &[u8], model_dir: &Path) -> Parse<RawMesh> {
    let (json, bin, format) = if bytes.starts_with(GLB_MAGIC) {
        let (j, b) = glb_chunks(bytes)?;
        (j, b, Format::Glb)
    } else {
        (crate::text::strip_utf8_bom(bytes), None, Format::Gltf)
    };
    let root =
        Root::from_slice(json).map_err(|e| malformed(format!("JSON line {}, column {}", e.line(), e.column()), e))?;
    check_extensions(&root)?;
    check_before_validation(&root)?;
    let mut reports = Vec::new();
    let validated = catch_unwind(AssertUnwindSafe(|| {
        root.validate(&root, js::Path::new, &mut |path, err| {
            reports.push((path().to_string(), err))
        });
    }));
    if validated.is_err() {
        return Err(malformed("glTF", "the glTF validator failed on this file"));
    }
    if let Some((path, err)) = reports.first() {
        let more = if reports.len() > 1 {
            format!(" (and {} more problems)", reports.len() - 1)
        } else {
            String::new()
        };
        return Err(malformed(path, format!("{}{more}", describe(*err))));
    }
    let buffers = load_buffers(&root, bin, model_dir)?;
    let mut raw = merge_scene(&root, &buffers)?;
    raw.format = Some(format);
    raw.texture = texture_of(&root, model_dir);
    Ok(raw)
}

fn describe(err: js::validation::Error) -> &'static str {
    use js::validation::Error as E;
    match err {
        E::IndexOutOfBounds => "index out of bounds",
        E::Invalid => "invalid value",
        E::Missing => "required property missing",
        E::Oversize => "value too large",
        E::Unsupported => "unsupported value",
    }
}

/// Refuses geometry compression before anything else: its accessors have no buffer views,
/// so every later check would report a confusing symptom instead of the cause.
fn check_extensions(root: &Root) -> Parse<()> {
    for ext in &root.extensions_required {
        if GEOMETRY_EXTENSIONS.contains(&ext.as_str()) {
            return Err(unsupported(format!(
                "the file requires {ext}, which sample does not decode"
            )));
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if prim
                .extensions
                .as_ref()
                .is_some_and(|e| e.others.contains_key("KHR_draco_mesh_compression"))
            {
                return Err(unsupported(format!(
                    "meshes[{m}].primitives[{p}] is Draco-compressed (KHR_draco_mesh_compression), which sample does not decode"
                )));
            }
        }
    }
    Ok(())
}

/// Checks the indices that gltf's validation dereferences without checking.
fn check_before_validation(root: &Root) -> Parse<()> {
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let refs = prim.attributes.values().chain(prim.indices.iter());
            for a in refs {
                if a.value() >= root.accessors.len() {
                    return Err(malformed(
                        format!("meshes[{m}].primitives[{p}]"),
                        format!(
                            "accessor {} does not exist ({} accessors)",
                            a.value(),
                            root.accessors.len()
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

fn load_buffers(root: &Root, bin: Option<&[u8]>, model_dir: &Path) -> Parse<Vec<Vec<u8>>> {
    let mut out = Vec::with_capacity(root.buffers.len());
    for (i, b) in root.buffers.iter().enumerate() {
        let place = format!("buffers[{i}]");
        let data = match b.uri.as_deref() {
            None => match (i, bin) {
                (0, Some(bin)) => bin.to_vec(),
                _ => return Err(malformed(place, "no uri and no GLB binary chunk")),
            },
            Some(uri) if uri.starts_with("data:") => decode_data_uri(uri).map_err(|m| malformed(&place, m))?,
            Some(uri) => {
                let path = confine(model_dir, &percent_decode(uri), &place)?;
                crate::text::read_regular_file(&path)
                    .map_err(|e| malformed(&place, format!("cannot read `{uri}`: {e}")))?
            }
        };
        let declared = b.byte_length.0;
        if (data.len() as u64) < declared {
            return Err(malformed(
                place,
                format!("byteLength is {declared} but the data has {} bytes", data.len()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

fn decode_data_uri(uri: &str) -> Result<Vec<u8>, String> {
    let (_, payload) = uri.split_once(";base64,").ok_or("only base64 data URIs are read")?;
    base64::engine::general_purpose::STANDARD
        .decode(payload.trim())
        .map_err(|e| format!("bad base64 in data URI: {e}"))
}

fn texture_of(root: &Root, model_dir: &Path) -> Option<PathBuf> {
    let info = root
        .materials
        .iter()
        .find_map(|m| m.pbr_metallic_roughness.base_color_texture.as_ref())?;
    let tex = root.textures.get(info.index.value())?;
    let image = root.images.get(tex.source.value())?;
    let uri = image.uri.as_deref().filter(|u| !u.starts_with("data:"))?;
    confine(model_dir, &percent_decode(uri), "image")
        .ok()
        .filter(|p| p.exists())
}

fn component_size(c: ComponentType) -> usize {
    match c {
        ComponentType::I8 | ComponentType::U8 => 1,
        ComponentType::I16 | ComponentType::U16 => 2,
        ComponentType::U32 | ComponentType::F32 => 4,
    }
}

fn type_width(t: Type) -> usize {
    match t {
        Type::Scalar => 1,
        Type::Vec2 => 2,
        Type::Vec3 => 3,
        Type::Vec4 | Type::Mat2 => 4,
        Type::Mat3 => 9,
        Type::Mat4 => 16,
    }
}

/// A validated accessor: element `i`, component `k` lives at `offset + i * stride + k * size`.
struct View<'a> {
    data: &'a [u8],
    offset: usize,
    stride: usize,
    count: usize,
    component: ComponentType,
    normalized: bool,
    zeros: bool,
}

impl View<'_> {
    fn component(&self, i: usize, k: usize) -> f32 {
        if self.zeros {
            return 0.0;
        }
        let at = self.offset + i * self.stride + k * component_size(self.component);
        let b = &self.data[at..];
        let n = self.normalized;
        match self.component {
            ComponentType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            ComponentType::U8 if n => f32::from(b[0]) / 255.0,
            ComponentType::U16 if n => f32::from(u16::from_le_bytes([b[0], b[1]])) / 65535.0,
            ComponentType::I8 if n => (f32::from(b[0] as i8) / 127.0).max(-1.0),
            ComponentType::I16 if n => (f32::from(i16::from_le_bytes([b[0], b[1]])) / 32767.0).max(-1.0),
            ComponentType::U8 => f32::from(b[0]),
            ComponentType::U16 => f32::from(u16::from_le_bytes([b[0], b[1]])),
            ComponentType::I8 => f32::from(b[0] as i8),
            ComponentType::I16 => f32::from(i16::from_le_bytes([b[0], b[1]])),
            ComponentType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        }
    }

    fn index(&self, i: usize) -> u32 {
        if self.zeros {
            return 0;
        }
        let b = &self.data[self.offset + i * self.stride..];
        match self.component {
            ComponentType::U8 => u32::from(b[0]),
            ComponentType::U16 => u32::from(u16::from_le_bytes([b[0], b[1]])),
            _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    }
}

/// Checks an accessor against what the attribute allows and against its buffer, returning a
/// reader that cannot go out of bounds.
fn view<'a>(
    root: &Root,
    buffers: &'a [Vec<u8>],
    index: usize,
    types: &[Type],
    components: &[(ComponentType, bool)],
    what: &str,
) -> Parse<View<'a>> {
    let place = format!("accessors[{index}] ({what})");
    let acc = root
        .accessors
        .get(index)
        .ok_or_else(|| malformed(&place, "does not exist"))?;
    let (Checked::Valid(ty), Checked::Valid(GenericComponentType(ct))) = (&acc.type_, &acc.component_type) else {
        return Err(malformed(&place, "invalid type or componentType"));
    };
    if !types.contains(ty) {
        return Err(malformed(&place, format!("type {ty:?} is not allowed for {what}")));
    }
    let normalized = acc.normalized;
    if !components
        .iter()
        .any(|&(c, n)| c == *ct && (n == normalized || c == ComponentType::F32))
    {
        return Err(malformed(
            &place,
            format!(
                "componentType {ct:?}{} is not allowed for {what}",
                if normalized { " normalized" } else { "" }
            ),
        ));
    }
    if acc.sparse.is_some() {
        return Err(unsupported(format!("{place}: sparse accessors")));
    }
    let count = usize::try_from(acc.count.0).map_err(|_| malformed(&place, "count too large"))?;
    let width = type_width(*ty);
    let elem = width * component_size(*ct);
    let Some(view_index) = acc.buffer_view else {
        // No buffer view and no sparse storage: all zeros, as the spec says. Bound the count by
        // what a file could plausibly describe, so a lying count cannot allocate gigabytes.
        if count > MAX_OUTPUT_VERTICES {
            return Err(malformed(&place, format!("count {count} without a buffer view")));
        }
        return Ok(View {
            data: &[],
            offset: 0,
            stride: 0,
            count,
            component: *ct,
            normalized,
            zeros: true,
        });
    };
    let bv_place = format!("bufferViews[{}]", view_index.value());
    let bv = root
        .buffer_views
        .get(view_index.value())
        .ok_or_else(|| malformed(&place, "its buffer view does not exist"))?;
    let data = buffers
        .get(bv.buffer.value())
        .ok_or_else(|| malformed(&bv_place, "its buffer does not exist"))?;
    let bv_offset = bv.byte_offset.map_or(0, |o| o.0) as usize;
    let bv_len = bv.byte_length.0 as usize;
    if bv_offset.checked_add(bv_len).is_none_or(|end| end > data.len()) {
        return Err(malformed(
            bv_place,
            format!(
                "bytes {bv_offset}..+{bv_len} run past its buffer of {} bytes",
                data.len()
            ),
        ));
    }
    let stride = bv.byte_stride.map_or(elem, |s| s.0);
    if stride < elem {
        return Err(malformed(
            bv_place,
            format!("byteStride {stride} is smaller than an element ({elem} bytes)"),
        ));
    }
    let acc_offset = acc.byte_offset.map_or(0, |o| o.0) as usize;
    if count > 0 {
        let needed = (count - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(acc_offset + elem))
            .ok_or_else(|| malformed(&place, "size overflows"))?;
        if needed > bv_len {
            return Err(malformed(
                &place,
                format!("needs {needed} bytes but its buffer view has {bv_len}"),
            ));
        }
    }
    Ok(View {
        data,
        offset: bv_offset + acc_offset,
        stride,
        count,
        component: *ct,
        normalized,
        zeros: false,
    })
}

/// One primitive decoded in its own space, shared by every node that instances it.
struct Prim {
    positions: Vec<Vec3>,
    normals: Option<Vec<Vec3>>,
    uvs: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec3>>,
    fields: Vec<(String, Vec<f32>)>,
    triangles: Vec<[u32; 3]>,
}

const F32: (ComponentType, bool) = (ComponentType::F32, false);
const U8N: (ComponentType, bool) = (ComponentType::U8, true);
const U16N: (ComponentType, bool) = (ComponentType::U16, true);

fn vec3s(v: &View) -> Vec<Vec3> {
    (0..v.count)
        .map(|i| Vec3::new(v.component(i, 0), v.component(i, 1), v.component(i, 2)))
        .collect()
}

fn decode_primitive(
    root: &Root,
    buffers: &[Vec<u8>],
    m: usize,
    p: usize,
    warnings: &mut Vec<String>,
) -> Parse<Option<Prim>> {
    let prim = &root.meshes[m].primitives[p];
    let place = format!("meshes[{m}].primitives[{p}]");
    let mode = match prim.mode {
        Checked::Valid(m) => m,
        Checked::Invalid => return Err(malformed(&place, "invalid mode")),
    };
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        warnings.push(format!("{place}: {mode:?} primitive skipped (not triangles)"));
        return Ok(None);
    }
    let attr = |s: Semantic| prim.attributes.get(&Checked::Valid(s)).map(|i| i.value());
    let pos_index = attr(Semantic::Positions).ok_or_else(|| malformed(&place, "no POSITION attribute"))?;
    let pos = view(root, buffers, pos_index, &[Type::Vec3], &[F32], "POSITION")?;
    let positions = vec3s(&pos);
    if let Some(v) = positions.iter().position(|p| !p.is_finite()) {
        return Err(malformed(
            format!("{place}, vertex {v}"),
            format!("non-finite position {}", positions[v]),
        ));
    }
    let n = positions.len();
    let same_count = |v: &View, what: &str| {
        if v.count == n {
            Ok(())
        } else {
            Err(malformed(
                &place,
                format!("{what} has {} elements, POSITION has {n}", v.count),
            ))
        }
    };
    let normals = match attr(Semantic::Normals) {
        Some(i) => {
            let v = view(root, buffers, i, &[Type::Vec3], &[F32], "NORMAL")?;
            same_count(&v, "NORMAL")?;
            let normals = vec3s(&v);
            let bad = normals
                .iter()
                .filter(|q| !(q.is_finite() && q.length_squared() > 1e-12))
                .count();
            if bad > 0 {
                warnings.push(format!(
                    "{place}: {bad} of {} NORMAL values have zero length or are not finite \
                     (sample estimates its own normals from the faces)",
                    normals.len()
                ));
            }
            Some(normals)
        }
        None => None,
    };
    let uvs = match attr(Semantic::TexCoords(0)) {
        Some(i) => {
            let v = view(root, buffers, i, &[Type::Vec2], &[F32, U8N, U16N], "TEXCOORD_0")?;
            same_count(&v, "TEXCOORD_0")?;
            Some(
                (0..v.count)
                    .map(|k| Vec2::new(v.component(k, 0), v.component(k, 1)))
                    .collect(),
            )
        }
        None => None,
    };
    let colors = match attr(Semantic::Colors(0)) {
        Some(i) => {
            let v = view(
                root,
                buffers,
                i,
                &[Type::Vec3, Type::Vec4],
                &[F32, U8N, U16N],
                "COLOR_0",
            )?;
            same_count(&v, "COLOR_0")?;
            Some(vec3s(&v))
        }
        None => None,
    };
    let mut fields = Vec::new();
    for (sem, acc) in &prim.attributes {
        if let Checked::Valid(Semantic::Extras(name)) = sem {
            let v = view(root, buffers, acc.value(), &[Type::Scalar], &[F32], &format!("_{name}"))?;
            same_count(&v, name)?;
            fields.push((name.clone(), (0..v.count).map(|k| v.component(k, 0)).collect()));
        }
    }
    let indices: Vec<u32> = match prim.indices {
        Some(i) => {
            let idx = view(
                root,
                buffers,
                i.value(),
                &[Type::Scalar],
                &[
                    (ComponentType::U8, false),
                    (ComponentType::U16, false),
                    (ComponentType::U32, false),
                ],
                "indices",
            )?;
            (0..idx.count).map(|k| idx.index(k)).collect()
        }
        None => (0..n as u32).collect(),
    };
    let mut triangles = Vec::with_capacity(indices.len() / 3);
    match mode {
        Mode::Triangles => {
            if !indices.len().is_multiple_of(3) {
                warnings.push(format!(
                    "{place}: {} indices is not a multiple of 3; the rest ignored",
                    indices.len()
                ));
            }
            triangles.extend(indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        Mode::TriangleStrip => strip(&indices, None, &mut triangles),
        _ => fan(&indices, &mut triangles),
    }
    if mode != Mode::Triangles && indices.len() < 3 {
        warnings.push(format!(
            "{place}: a {mode:?} of {} indices makes no triangle",
            indices.len()
        ));
    }
    for (f, t) in triangles.iter().enumerate() {
        if let Some(&bad) = t.iter().find(|&&i| i as usize >= n) {
            return Err(malformed(
                format!("{place}, face {f}"),
                format!("vertex index {bad} out of range ({n} vertices)"),
            ));
        }
    }
    Ok(Some(Prim {
        positions,
        normals,
        uvs,
        colors,
        fields,
        triangles,
    }))
}

fn local_matrix(node: &js::Node) -> Mat4 {
    if let Some(m) = node.matrix {
        return Mat4::from_cols_array(&m);
    }
    let t = node.translation.map_or(Vec3::ZERO, Vec3::from_array);
    let r = node
        .rotation
        .map_or(Quat::IDENTITY, |q| Quat::from_array(q.0).normalize());
    let s = node.scale.map_or(Vec3::ONE, Vec3::from_array);
    Mat4::from_scale_rotation_translation(s, r, t)
}

fn merge_scene(root: &Root, buffers: &[Vec<u8>]) -> Parse<RawMesh> {
    let mut raw = RawMesh::default();
    // Roots: the default scene, else the first scene, else every node no other node names.
    let roots: Vec<usize> = match root
        .scene
        .map(|s| s.value())
        .or(if root.scenes.is_empty() { None } else { Some(0) })
    {
        Some(s) => root
            .scenes
            .get(s)
            .ok_or_else(|| malformed("scene", format!("scene {s} does not exist")))?
            .nodes
            .iter()
            .map(|n| n.value())
            .collect(),
        None => {
            let mut child = vec![false; root.nodes.len()];
            for n in &root.nodes {
                for c in n.children.iter().flatten() {
                    if let Some(x) = child.get_mut(c.value()) {
                        *x = true;
                    }
                }
            }
            (0..root.nodes.len()).filter(|&i| !child[i]).collect()
        }
    };
    let mut cache: HashMap<(usize, usize), Option<Prim>> = HashMap::new();
    let mut instances: Vec<(Mat4, usize, usize)> = Vec::new();
    let mut visits = 0usize;
    let mut path: Vec<usize> = Vec::new();
    fn walk(
        root: &Root,
        node: usize,
        parent: Mat4,
        path: &mut Vec<usize>,
        visits: &mut usize,
        out: &mut Vec<(Mat4, usize, usize)>,
    ) -> Parse<()> {
        let place = format!("nodes[{node}]");
        let n = root
            .nodes
            .get(node)
            .ok_or_else(|| malformed(&place, "does not exist"))?;
        if path.contains(&node) {
            return Err(malformed(place, "the node hierarchy has a loop"));
        }
        *visits += 1;
        if *visits > MAX_NODE_VISITS {
            return Err(malformed(place, format!("more than {MAX_NODE_VISITS} node instances")));
        }
        let local = local_matrix(n);
        // A zero scale (or a singular matrix) would flatten the mesh to a plane, a line or a
        // point, with no normal to speak of; say which node's transform does it.
        let det = local.determinant();
        if !local.is_finite() || det == 0.0 || !det.is_finite() {
            let what = match (n.matrix, n.scale) {
                (Some(_), _) => "its `matrix` is singular or not finite".to_owned(),
                (None, Some(s)) => format!("its `scale` {s:?} has a zero or non-finite factor"),
                (None, None) => "its transform is not finite".to_owned(),
            };
            return Err(malformed(place, format!("{what}: the mesh would collapse")));
        }
        let world = parent * local;
        if let Some(m) = n.mesh {
            let mesh = root
                .meshes
                .get(m.value())
                .ok_or_else(|| malformed(&place, "its mesh does not exist"))?;
            for p in 0..mesh.primitives.len() {
                out.push((world, m.value(), p));
            }
        }
        path.push(node);
        for c in n.children.iter().flatten() {
            walk(root, c.value(), world, path, visits, out)?;
        }
        path.pop();
        Ok(())
    }
    for r in roots {
        walk(root, r, Mat4::IDENTITY, &mut path, &mut visits, &mut instances)?;
    }

    let (mut all_normals, mut all_uvs, mut all_colors) = (true, true, true);
    let mut field_names: Option<Vec<String>> = None;
    for &(_, m, p) in &instances {
        if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((m, p)) {
            e.insert(decode_primitive(root, buffers, m, p, &mut raw.warnings)?);
        }
        if let Some(prim) = &cache[&(m, p)] {
            all_normals &= prim.normals.is_some();
            all_uvs &= prim.uvs.is_some();
            all_colors &= prim.colors.is_some();
            let names: Vec<String> = prim.fields.iter().map(|f| f.0.clone()).collect();
            field_names = Some(match field_names {
                None => names,
                Some(prev) => prev.into_iter().filter(|n| names.contains(n)).collect(),
            });
        }
    }
    let field_names = field_names.unwrap_or_default();
    let (mut normals, mut uvs, mut colors) = (Vec::new(), Vec::new(), Vec::new());
    let mut fields: Vec<Vec<f32>> = vec![Vec::new(); field_names.len()];
    let mut dropped = Vec::new();
    for &(world, m, p) in &instances {
        let Some(prim) = &cache[&(m, p)] else { continue };
        let base = raw.positions.len();
        if base + prim.positions.len() > MAX_OUTPUT_VERTICES {
            return Err(malformed(
                "scene",
                format!("instancing expands to more than {MAX_OUTPUT_VERTICES} vertices"),
            ));
        }
        raw.positions
            .extend(prim.positions.iter().map(|&q| world.transform_point3(q)));
        let normal_matrix = Mat3::from_mat4(world).inverse().transpose();
        let flip = world.determinant() < 0.0;
        raw.triangles.extend(prim.triangles.iter().map(|t| {
            let t = t.map(|i| i + base as u32);
            if flip { [t[0], t[2], t[1]] } else { t }
        }));
        if all_normals {
            // Untransformed instances keep their normals bit for bit (a file's own values).
            if world == Mat4::IDENTITY {
                normals.extend(prim.normals.iter().flatten());
            } else {
                normals.extend(
                    prim.normals
                        .iter()
                        .flatten()
                        .map(|&nn| (normal_matrix * nn).normalize_or_zero()),
                );
            }
        }
        if all_uvs {
            uvs.extend(prim.uvs.iter().flatten());
        }
        if all_colors {
            colors.extend(prim.colors.iter().flatten());
        }
        for (k, name) in field_names.iter().enumerate() {
            let f = prim
                .fields
                .iter()
                .find(|f| &f.0 == name)
                .expect("name in every primitive");
            fields[k].extend(&f.1);
        }
    }
    let any = |f: fn(&Prim) -> bool| cache.values().flatten().any(f);
    if !all_normals && any(|p| p.normals.is_some()) {
        dropped.push("NORMAL");
    }
    if !all_uvs && any(|p| p.uvs.is_some()) {
        dropped.push("TEXCOORD_0");
    }
    if !all_colors && any(|p| p.colors.is_some()) {
        dropped.push("COLOR_0");
    }
    if !dropped.is_empty() {
        raw.warnings.push(format!(
            "{} present on some primitives only; dropped",
            dropped.join(", ")
        ));
    }
    let has_any = !raw.positions.is_empty();
    raw.normals = (all_normals && has_any).then_some(normals);
    raw.uvs = (all_uvs && has_any).then_some(uvs);
    raw.colors = (all_colors && has_any).then_some(colors);
    raw.fields = field_names.into_iter().zip(fields).collect();
    if instances.is_empty() {
        raw.warnings.push("the scene has no meshes".into());
    }
    Ok(raw)
}
