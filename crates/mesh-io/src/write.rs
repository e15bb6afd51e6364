//! Writers: PLY binary little-endian (everything, fields as float properties), OBJ (+ MTL
//! when a texture is given) and GLB (POSITION, NORMAL, COLOR_0, TEXCOORD_0, and each field as
//! an application-specific `_NAME` attribute). Each writes a temporary file beside the
//! target, syncs it and renames it into place.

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
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let n = mesh.vertex_count();
    // Each attribute: its own buffer view, 4-byte aligned.
    let mut push = |bytes: Vec<u8>, count: usize, ty: &str, component: u32, extra: String, target: u32| {
        let offset = bin.len();
        bin.extend(&bytes);
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(format!(
            r#"{{"buffer":0,"byteOffset":{offset},"byteLength":{},"target":{target}}}"#,
            bytes.len()
        ));
        accessors.push(format!(
            r#"{{"bufferView":{},"componentType":{component},"count":{count},"type":"{ty}"{extra}}}"#,
            views.len() - 1
        ));
        accessors.len() - 1
    };
    let floats = |v: &mut dyn Iterator<Item = f32>| v.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let mut attributes = Vec::new();
    let bbox = mesh.bounding_box();
    let minmax = bbox.map_or(String::new(), |b| {
        format!(
            r#","min":[{},{},{}],"max":[{},{},{}]"#,
            b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z
        )
    });
    let pos = push(
        floats(&mut mesh.positions().iter().flat_map(|p| p.to_array())),
        n,
        "VEC3",
        5126,
        minmax,
        34962,
    );
    attributes.push(format!(r#""POSITION":{pos}"#));
    if let Some(nn) = mesh.normals() {
        let a = push(
            floats(&mut nn.iter().flat_map(|p| p.to_array())),
            n,
            "VEC3",
            5126,
            String::new(),
            34962,
        );
        attributes.push(format!(r#""NORMAL":{a}"#));
    }
    if let Some(c) = mesh.colors() {
        let a = push(
            floats(&mut c.iter().flat_map(|p| p.to_array())),
            n,
            "VEC3",
            5126,
            String::new(),
            34962,
        );
        attributes.push(format!(r#""COLOR_0":{a}"#));
    }
    if let Some(uv) = mesh.uvs() {
        let a = push(
            floats(&mut uv.iter().flat_map(|p| p.to_array())),
            n,
            "VEC2",
            5126,
            String::new(),
            34962,
        );
        attributes.push(format!(r#""TEXCOORD_0":{a}"#));
    }
    for (name, values) in mesh.fields() {
        let a = push(
            floats(&mut values.iter().copied()),
            n,
            "SCALAR",
            5126,
            String::new(),
            34962,
        );
        attributes.push(format!(r#""_{}":{a}"#, json_escape(name)));
    }
    let idx_bytes: Vec<u8> = mesh
        .triangles()
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let idx = push(
        idx_bytes,
        mesh.triangle_count() * 3,
        "SCALAR",
        5125,
        String::new(),
        34963,
    );
    let json = format!(
        r#"{{"asset":{{"version":"2.0","generator":"sample"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],"meshes":[{{"primitives":[{{"attributes":{{{}}},"indices":{idx},"mode":4}}]}}],"buffers":[{{"byteLength":{}}}],"bufferViews":[{}],"accessors":[{}]}}"#,
        attributes.join(","),
        bin.len(),
        views.join(","),
        accessors.join(",")
    );
    let mut json = json.into_bytes();
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let total = u32::try_from(total).map_err(|_| io::Error::other("mesh too large for a GLB (4 GiB)"))?;
    w.write_all(b"glTF")?;
    w.write_all(&2u32.to_le_bytes())?;
    w.write_all(&total.to_le_bytes())?;
    w.write_all(&(json.len() as u32).to_le_bytes())?;
    w.write_all(b"JSON")?;
    w.write_all(&json)?;
    w.write_all(&(bin.len() as u32).to_le_bytes())?;
    w.write_all(b"BIN\0")?;
    w.write_all(&bin)?;
    Ok(())
}

fn json_escape(s: &str) -> String {
    s.chars()
        .flat_map(|c| match c {
            '"' => vec!['\\', '"'],
            '\\' => vec!['\\', '\\'],
            c => vec![c],
        })
        .collect()
}
