//! Reading and writing triangle meshes: OBJ, PLY (ascii, binary little- and big-endian),
//! glTF 2.0 / GLB, OFF (ascii and binary) and STL (ascii and binary), gzip read transparently.
//!
//! Every loader sits behind one validation layer of ours ([`raw::RawMesh::into_mesh`] and the
//! checks in each format module), because the parsers underneath accept much that is wrong.
//! A refusal always names the file, the place (line, element, face, vertex, accessor) and the
//! problem; no input panics or allocates more than its own size can justify.
//!
//! Architecture invariant: loaders never read outside the model's own folder (see
//! [`confine`]); writers always write a temporary file beside the target and rename it into
//! place, so a crash never leaves a half-written mesh where a good one was.

mod confine;
mod error;
mod format;
mod gltf_read;
mod obj;
mod off;
mod ply;
mod raw;
mod stl;
mod text;
mod write;

use std::path::{Path, PathBuf};

use sample_mesh::Mesh;

pub use error::LoadError;
pub use format::Format;
pub use text::read_regular_file;
pub use write::{
    STALE_TEMPORARY, SaveError, SaveOptions, TEMPORARY_PREFIX, save, save_with_progress, sweep_stale_temporaries,
    write_atomically,
};

/// A mesh as loaded from a file, with what the loader had to say about it.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The mesh, with the file's vertices in the file's order.
    pub mesh: Mesh,
    /// The format the content was read as (which may differ from what the extension says).
    pub format: Format,
    /// Things the user should know that did not stop the load (dropped attributes, skipped
    /// primitives, an extension that lied).
    pub warnings: Vec<String>,
    /// A texture image the file's material refers to, resolved inside the model's folder.
    pub texture: Option<PathBuf>,
}

/// Hard limit on what a gzip file may expand to: beyond this it is refused, not read.
pub const MAX_DECOMPRESSED_BYTES: u64 = 8 << 30;

/// Loads a mesh, choosing the format from the extension and the content.
pub fn load(path: &Path) -> Result<Loaded, LoadError> {
    let bytes = text::read_regular_file(path)?;
    load_bytes(path, &bytes)
}

/// Loads a mesh from bytes already in memory; `path` names the file in messages, chooses the
/// format with the content, and is the folder external references are resolved against.
pub fn load_bytes(path: &Path, bytes: &[u8]) -> Result<Loaded, LoadError> {
    load_bytes_with_progress(path, bytes, &|_| {})
}

/// [`load_bytes`], reporting the fraction of the text parsed to `progress` as it goes (OBJ,
/// the slowest to parse: 0.7-0.8 s for a million vertices on one thread here; the binary formats in a
/// fraction of that and report only their end).
pub fn load_bytes_with_progress(path: &Path, bytes: &[u8], progress: &dyn Fn(f32)) -> Result<Loaded, LoadError> {
    let (bytes, gz) = text::maybe_gunzip(path, bytes)?;
    let named = format::from_extension(path, gz);
    let sniffed = format::sniff(&bytes);
    let mut warnings = Vec::new();
    let format = match (named, sniffed) {
        (Some(n), Some(s)) if !n.same_family(s) => {
            warnings.push(format!(
                "the extension says {} but the content is {}; read as {}",
                n.family_name(),
                s.family_name(),
                s.family_name()
            ));
            s
        }
        (_, Some(s)) => s,
        (Some(n), None) => n,
        (None, None) => {
            return Err(LoadError::Unsupported {
                path: path.to_owned(),
                message: "unknown format: neither the extension nor the content is OBJ, PLY, \
                          glTF, GLB, OFF or STL"
                    .into(),
            });
        }
    };
    let model_dir = path.parent().unwrap_or(Path::new("."));
    let parsed = match format {
        Format::Obj => obj::read(&bytes, model_dir, progress),
        Format::Ply(_) => ply::read(&bytes),
        Format::Gltf | Format::Glb => gltf_read::read(&bytes, model_dir),
        Format::Off | Format::OffBinary => off::read(&bytes),
        Format::StlAscii | Format::StlBinary => stl::read(&bytes),
    };
    let raw = parsed.map_err(|p| p.at(path))?;
    let format = raw.format.unwrap_or(format);
    let texture = raw.texture.clone();
    let (mesh, more) = raw.into_mesh().map_err(|p| p.at(path))?;
    // Every stage works on triangles: an empty file, one of comments or whitespace, or a glTF
    // scene without meshes would otherwise fail three nodes later as "eps = 0" (vertices
    // without faces are refused while the mesh is assembled).
    if mesh.triangle_count() == 0 {
        return Err(LoadError::Malformed {
            path: path.to_owned(),
            place: "faces".into(),
            message: "no triangles: the file holds no vertices and no faces, nothing to process".into(),
        });
    }
    warnings.extend(more);
    Ok(Loaded {
        mesh,
        format,
        warnings,
        texture,
    })
}

#[cfg(test)]
mod roundtrip_tests;
