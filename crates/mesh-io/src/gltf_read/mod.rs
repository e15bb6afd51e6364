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

mod accessors;
mod container;
mod scene;

use accessors::*;
use container::*;
use scene::*;

/// Extensions that change how geometry is stored: a file requiring one cannot be read right.
const GEOMETRY_EXTENSIONS: &[&str] = &[
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_mesh_quantization",
];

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
