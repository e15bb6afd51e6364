//! What the nodes that touch files share: the `path` a writing node writes to and its
//! `file` output, and the texture a UV-mapped mesh is rendered or saved with (read, watched
//! and fingerprinted for the cache key). `save` and `render` both use these; neither imports
//! the other.

use std::io::Cursor;

use crate::port_type;

use image::RgbImage;
use sample_engine::{Fingerprint, NodeError, ParamSpec, Params, PortSpec};
use sample_render::checker;

/// The output both save kinds have: the file they wrote.
pub(crate) fn written_port() -> PortSpec {
    PortSpec::new("file", port_type::WRITTEN, "the file written")
}

pub(crate) fn path_param() -> ParamSpec {
    ParamSpec::path("path", "the output file, relative to the graph file")
}

/// The file a path parameter names (none when it is empty), without touching the disk.
pub(crate) fn named_file(params: &Params, name: &str) -> Vec<std::path::PathBuf> {
    params
        .text(name)
        .ok()
        .filter(|p| !p.is_empty())
        .map(|p| vec![p.into()])
        .unwrap_or_default()
}

/// The file a writing node's `path` names.
pub(crate) fn target_path(params: &Params) -> Vec<std::path::PathBuf> {
    named_file(params, "path")
}

pub(crate) fn target(params: &Params) -> Result<std::path::PathBuf, NodeError> {
    let p = Some(params.text("path")?)
        .filter(|p| !p.is_empty())
        .ok_or("parameter `path` is empty")?;
    let p = std::path::PathBuf::from(p);
    if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    Ok(p)
}

/// The texture a UV-mapped mesh is shown (or saved) with: the file given, or the checker.
pub(crate) fn texture(params: &Params) -> Result<RgbImage, NodeError> {
    match Some(params.text("texture")?).filter(|t| !t.is_empty()) {
        None => Ok(checker(512)),
        Some(path) => image::open(path)
            .map(|i| i.to_rgb8())
            .map_err(|e| format!("{path}: cannot read the texture: {e}").into()),
    }
}

/// An image as PNG bytes.
pub(crate) fn png(image: &RgbImage) -> Result<Vec<u8>, NodeError> {
    let mut bytes = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// The texture file a node reads, for `sample watch`.
pub(crate) fn texture_reads(params: &Params) -> Vec<std::path::PathBuf> {
    named_file(params, "texture")
}

/// The texture file's content, for the cache key of a node that reads it.
pub(crate) fn texture_fingerprint(params: &Params) -> Result<Option<Fingerprint>, NodeError> {
    match Some(params.text("texture")?).filter(|t| !t.is_empty()) {
        None => Ok(None),
        Some(p) => {
            let (fp, _) = crate::file_fingerprints::file_fingerprint_with(
                std::path::Path::new(p),
                sample_mesh_io::read_regular_file,
            )
            .map_err(|e| e.to_string())?;
            Ok(Some(fp))
        }
    }
}

pub(crate) fn texture_param() -> ParamSpec {
    ParamSpec::path(
        "texture",
        "an image for UV-mapped meshes (PNG; empty: a built-in checker)",
    )
}

/// The file effects of a node that writes its `path` and reads its `texture` (`save`,
/// `render`): inside its `impl NodeKind`, so the four methods are written once.
macro_rules! writes_path_reads_texture {
    () => {
        fn has_effects(&self) -> bool {
            true
        }
        fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
            $crate::files::target_path(params)
        }
        fn reads(&self, params: &Params) -> Vec<std::path::PathBuf> {
            $crate::files::texture_reads(params)
        }
        fn external_fingerprint(
            &self,
            params: &Params,
        ) -> Result<Option<sample_engine::Fingerprint>, sample_engine::NodeError> {
            $crate::files::texture_fingerprint(params)
        }
    };
}
pub(crate) use writes_path_reads_texture;
