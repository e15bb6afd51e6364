//! Writers: PLY binary little-endian (everything, fields as float properties), OBJ (+ MTL
//! when a texture is given) and GLB (POSITION, NORMAL, COLOR_0, TEXCOORD_0, and each field as
//! an application-specific `_NAME` attribute; its JSON and container by the `gltf` crate).
//! Each writes a temporary file beside the target, syncs it and renames it into place.

use std::fmt::Write as _;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use sample_mesh::Mesh;

/// Options for [`save`].
#[derive(Clone, Debug, Default)]
pub struct SaveOptions {
    /// A texture image for OBJ's material (`map_Kd`), referenced relative to the OBJ.
    pub texture: Option<PathBuf>,
}

/// Why a mesh could not be saved.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    /// Writing or renaming failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The target file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: io::Error,
    },
    /// The extension names no format sample writes.
    #[error("{}: cannot write this format (write .ply, .obj or .glb)", path.display())]
    UnknownFormat {
        /// The target file.
        path: PathBuf,
    },
    /// A field name cannot be stored in the format (PLY names have no white space).
    #[error("{}: field name `{name}` cannot be written: {why}", path.display())]
    BadFieldName {
        /// The target file.
        path: PathBuf,
        /// The field.
        name: String,
        /// Why not.
        why: &'static str,
    },
}

/// Writes `mesh` to `path` in the format its extension names; returns warnings about what
/// the format could not hold.
pub fn save(mesh: &Mesh, path: &Path, options: &SaveOptions) -> Result<Vec<String>, SaveError> {
    save_with_progress(mesh, path, options, &|_| {})
}

/// [`save`], reporting the fraction of the mesh file written (every MiB; an estimate for
/// OBJ, whose size depends on the digits printed) to `progress`.
pub fn save_with_progress(
    mesh: &Mesh,
    path: &Path,
    options: &SaveOptions,
    progress: &dyn Fn(f32),
) -> Result<Vec<String>, SaveError> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    let mut warnings = Vec::new();
    for name in mesh.fields().keys() {
        if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(SaveError::BadFieldName {
                path: path.to_owned(),
                name: name.clone(),
                why: "names must be non-empty with no white space",
            });
        }
    }
    match ext.as_deref() {
        Some("ply") => atomic_write(path, |w| {
            write_ply(mesh, &mut Reporting::new(w, binary_size(mesh), progress))
        })?,
        Some("glb") => atomic_write(path, |w| {
            write_glb(mesh, &mut Reporting::new(w, binary_size(mesh), progress))
        })?,
        Some("obj") => {
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let mtl = options.texture.as_ref().map(|t| (format!("{stem}.mtl"), t));
            if let Some((mtl_name, texture)) = &mtl {
                let dir = path.parent().unwrap_or(Path::new("."));
                let texture_ref = relative_to(texture, dir);
                atomic_write(&dir.join(mtl_name), |w| {
                    write!(
                        w,
                        "# written by sample\nnewmtl material0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {texture_ref}\n"
                    )
                })?;
            }
            if !mesh.fields().is_empty() {
                warnings.push(format!(
                    "OBJ has no place for per-vertex fields; {} not written (use .ply or .glb)",
                    mesh.fields().keys().cloned().collect::<Vec<_>>().join(", ")
                ));
            }
            // Printed, a float takes about 2.5 times its 4 bytes (`-0.123456` and a space).
            let expected = binary_size(mesh) * 5 / 2;
            atomic_write(path, |w| {
                write_obj(
                    mesh,
                    mtl.as_ref().map(|m| m.0.as_str()),
                    &mut Reporting::new(w, expected, progress),
                )
            })?;
        }
        _ => return Err(SaveError::UnknownFormat { path: path.to_owned() }),
    }
    Ok(warnings)
}

/// About the bytes of the mesh's data in a binary file: what [`Reporting`] measures against.
fn binary_size(mesh: &Mesh) -> u64 {
    let mut per_vertex = 12 + 4 * mesh.fields().len() as u64;
    per_vertex += if mesh.normals().is_some() { 12 } else { 0 };
    per_vertex += if mesh.colors().is_some() { 3 } else { 0 };
    per_vertex += if mesh.uvs().is_some() { 8 } else { 0 };
    (mesh.vertex_count() as u64 * per_vertex + mesh.triangle_count() as u64 * 13).max(1)
}

/// A writer that reports the fraction of an expected size written so far, each MiB, never
/// reaching 1 before the end (the caller reports the end).
struct Reporting<'a> {
    inner: &'a mut dyn Write,
    written: u64,
    expected: u64,
    next_report: u64,
    progress: &'a dyn Fn(f32),
}

impl<'a> Reporting<'a> {
    const EVERY: u64 = 1 << 20;

    fn new(inner: &'a mut dyn Write, expected: u64, progress: &'a dyn Fn(f32)) -> Self {
        Self {
            inner,
            written: 0,
            expected,
            next_report: Self::EVERY,
            progress,
        }
    }
}

impl Write for Reporting<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        // At most a report's worth at a time, so one large buffer (a GLB's) moves the bar too.
        let n = self.inner.write(&buf[..buf.len().min(Self::EVERY as usize)])?;
        self.written += n as u64;
        if self.written >= self.next_report {
            (self.progress)((self.written as f64 / self.expected as f64).min(0.99) as f32);
            self.next_report = self.written + Self::EVERY;
        }
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

fn relative_to(file: &Path, dir: &Path) -> String {
    let abs = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_owned());
    let (f, d) = (abs(file), abs(dir));
    match f.strip_prefix(&d) {
        Ok(rel) => rel.to_string_lossy().replace('\\', "/"),
        Err(_) => f.to_string_lossy().into_owned(),
    }
}

/// The prefix of the temporary files [`write_atomically`] writes beside their target.
pub const TEMPORARY_PREFIX: &str = ".sample-tmp-";

/// A temporary file not modified for this long was left by a writer that died (a write
/// streams its bytes, so a live one's file changes all the time).
pub const STALE_TEMPORARY: std::time::Duration = std::time::Duration::from_secs(300);

/// Removes the temporary files of [`write_atomically`] in `dir` that are stale (see
/// [`STALE_TEMPORARY`]): what a killed run left beside its outputs. Returns how many.
pub fn sweep_stale_temporaries(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let ours = e.file_name().to_string_lossy().starts_with(TEMPORARY_PREFIX);
        let stale = e
            .metadata()
            .ok()
            .filter(|m| m.is_file())
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > STALE_TEMPORARY);
        if ours && stale && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Writes `bytes` to `path` through a temporary file in the same folder, synced, then renamed
/// into place: a crash never leaves a half-written file where a good one was.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), SaveError> {
    atomic_write(path, |w| w.write_all(bytes))
}

/// Writes through a temporary file in the target's folder, then renames it into place.
pub(crate) fn atomic_write(path: &Path, body: impl FnOnce(&mut dyn Write) -> io::Result<()>) -> Result<(), SaveError> {
    let io = |source| SaveError::Io {
        path: path.to_owned(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMPORARY_PREFIX);
    // A new file gets the usual 0644 (less the umask), a replaced one keeps its mode, rather
    // than the temporary file's private 0600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path).map_or(0o644, |m| m.permissions().mode() & 0o7777);
        builder.permissions(std::fs::Permissions::from_mode(mode));
    }
    let tmp = builder.tempfile_in(dir).map_err(io)?;
    {
        let mut w = BufWriter::with_capacity(1 << 20, tmp.as_file());
        body(&mut w).map_err(io)?;
        w.flush().map_err(io)?;
    }
    tmp.as_file().sync_all().map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

fn write_ply(mesh: &Mesh, w: &mut dyn Write) -> io::Result<()> {
    let mut h = String::from("ply\nformat binary_little_endian 1.0\ncomment written by sample\n");
    let _ = writeln!(h, "element vertex {}", mesh.vertex_count());
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if mesh.normals().is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.colors().is_some() {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if mesh.uvs().is_some() {
        h.push_str("property float u\nproperty float v\n");
    }
    for name in mesh.fields().keys() {
        let _ = writeln!(h, "property float {name}");
    }
    let _ = writeln!(h, "element face {}", mesh.triangle_count());
    h.push_str("property list uchar int vertex_indices\nend_header\n");
    w.write_all(h.as_bytes())?;
    let fields: Vec<&[f32]> = mesh.fields().values().map(Vec::as_slice).collect();
    let mut rec = Vec::with_capacity(64);
    for i in 0..mesh.vertex_count() {
        rec.clear();
        for c in mesh.positions()[i].to_array() {
            rec.extend(c.to_le_bytes());
        }
        if let Some(n) = mesh.normals() {
            for c in n[i].to_array() {
                rec.extend(c.to_le_bytes());
            }
        }
        if let Some(col) = mesh.colors() {
            rec.extend(col[i].to_array().map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        if let Some(uv) = mesh.uvs() {
            for c in uv[i].to_array() {
                rec.extend(c.to_le_bytes());
            }
        }
        for f in &fields {
            rec.extend(f[i].to_le_bytes());
        }
        w.write_all(&rec)?;
    }
    for t in mesh.triangles() {
        rec.clear();
        rec.push(3);
        for &i in t {
            rec.extend((i as i32).to_le_bytes());
        }
        w.write_all(&rec)?;
    }
    Ok(())
}

fn write_obj(mesh: &Mesh, mtl: Option<&str>, w: &mut dyn Write) -> io::Result<()> {
    writeln!(
        w,
        "# written by sample: {} vertices, {} triangles",
        mesh.vertex_count(),
        mesh.triangle_count()
    )?;
    if let Some(m) = mtl {
        writeln!(w, "mtllib {m}\nusemtl material0")?;
    }
    // `{}` prints the shortest text that reads back to the same f32, so positions round-trip.
    for (i, p) in mesh.positions().iter().enumerate() {
        match mesh.colors() {
            Some(c) => writeln!(w, "v {} {} {} {} {} {}", p.x, p.y, p.z, c[i].x, c[i].y, c[i].z)?,
            None => writeln!(w, "v {} {} {}", p.x, p.y, p.z)?,
        }
    }
    for uv in mesh.uvs().into_iter().flatten() {
        writeln!(w, "vt {} {}", uv.x, uv.y)?;
    }
    for n in mesh.normals().into_iter().flatten() {
        writeln!(w, "vn {} {} {}", n.x, n.y, n.z)?;
    }
    let (has_uv, has_n) = (mesh.uvs().is_some(), mesh.normals().is_some());
    for t in mesh.triangles() {
        let c = t.map(|i| i + 1);
        match (has_uv, has_n) {
            (true, true) => writeln!(w, "f {0}/{0}/{0} {1}/{1}/{1} {2}/{2}/{2}", c[0], c[1], c[2])?,
            (true, false) => writeln!(w, "f {0}/{0} {1}/{1} {2}/{2}", c[0], c[1], c[2])?,
            (false, true) => writeln!(w, "f {0}//{0} {1}//{1} {2}//{2}", c[0], c[1], c[2])?,
            (false, false) => writeln!(w, "f {} {} {}", c[0], c[1], c[2])?,
        }
    }
    Ok(())
}

fn write_glb(mesh: &Mesh, w: &mut dyn Write) -> io::Result<()> {
    use gltf::json::validation::{Checked, USize64};
    use gltf::json::{self, accessor, buffer, mesh as jmesh};
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some("sample".into()),
            version: "2.0".into(),
            ..Default::default()
        },
        ..Default::default()
    };
    let buffer = root.push(json::Buffer {
        byte_length: USize64(0),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let mut bin: Vec<u8> = Vec::new();
    // Each attribute: its own buffer view, 4-byte aligned.
    let mut push = |root: &mut json::Root,
                    bytes: Vec<u8>,
                    count: usize,
                    ty: accessor::Type,
                    component: accessor::ComponentType,
                    target: buffer::Target| {
        let view = root.push(buffer::View {
            buffer,
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(bin.len())),
            byte_stride: None,
            name: None,
            target: Some(Checked::Valid(target)),
            extensions: None,
            extras: Default::default(),
        });
        bin.extend(&bytes);
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        root.push(accessor::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Checked::Valid(accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Checked::Valid(ty),
            min: None,
            max: None,
            name: None,
            normalized: false,
            sparse: None,
        })
    };
    let floats = |v: &mut dyn Iterator<Item = f32>| v.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let n = mesh.vertex_count();
    let (vec2, vec3, scalar) = (accessor::Type::Vec2, accessor::Type::Vec3, accessor::Type::Scalar);
    let (f32_, u32_) = (accessor::ComponentType::F32, accessor::ComponentType::U32);
    let vertices = buffer::Target::ArrayBuffer;
    let mut attributes = std::collections::BTreeMap::new();
    let mut attribute = |root: &mut json::Root, semantic, bytes, ty| {
        let a = push(root, bytes, n, ty, f32_, vertices);
        attributes.insert(Checked::Valid(semantic), a);
        a
    };
    let positions = floats(&mut mesh.positions().iter().flat_map(|p| p.to_array()));
    let pos = attribute(&mut root, jmesh::Semantic::Positions, positions, vec3);
    // glTF requires POSITION's bounds.
    if let Some(b) = mesh.bounding_box() {
        let accessor = &mut root.accessors[pos.value()];
        accessor.min = Some(json::Value::from(b.min.to_array().to_vec()));
        accessor.max = Some(json::Value::from(b.max.to_array().to_vec()));
    }
    if let Some(nn) = mesh.normals() {
        let bytes = floats(&mut nn.iter().flat_map(|p| p.to_array()));
        attribute(&mut root, jmesh::Semantic::Normals, bytes, vec3);
    }
    if let Some(c) = mesh.colors() {
        let bytes = floats(&mut c.iter().flat_map(|p| p.to_array()));
        attribute(&mut root, jmesh::Semantic::Colors(0), bytes, vec3);
    }
    if let Some(uv) = mesh.uvs() {
        let bytes = floats(&mut uv.iter().flat_map(|p| p.to_array()));
        attribute(&mut root, jmesh::Semantic::TexCoords(0), bytes, vec2);
    }
    for (name, values) in mesh.fields() {
        let bytes = floats(&mut values.iter().copied());
        attribute(&mut root, jmesh::Semantic::Extras(name.clone()), bytes, scalar);
    }
    let indices: Vec<u8> = mesh
        .triangles()
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let indices = push(
        &mut root,
        indices,
        mesh.triangle_count() * 3,
        scalar,
        u32_,
        buffer::Target::ElementArrayBuffer,
    );
    root.buffers[buffer.value()].byte_length = USize64::from(bin.len());
    let primitive = jmesh::Primitive {
        attributes,
        extensions: None,
        extras: Default::default(),
        indices: Some(indices),
        material: None,
        mode: Checked::Valid(jmesh::Mode::Triangles),
        targets: None,
    };
    let mesh_index = root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: None,
        primitives: vec![primitive],
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(mesh_index),
        ..Default::default()
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: vec![node],
    });
    root.scene = Some(scene);
    let json = root.to_vec().map_err(io::Error::other)?;
    // The container's sizes are 32-bit.
    if 12 + 8 + json.len() + 3 + 8 + bin.len() > u32::MAX as usize {
        return Err(io::Error::other("mesh too large for a GLB (4 GiB)"));
    }
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0, // computed by the writer
        },
        json: json.into(),
        bin: Some(bin.into()),
    };
    glb.to_writer(w).map_err(io::Error::other)
}
