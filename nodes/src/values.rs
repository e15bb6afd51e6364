//! The values that flow between the catalogue's nodes, each with a content fingerprint.

use std::any::Any;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::sync::Arc;

use crate::port_type;

use glam::{Vec2, Vec3};
use sample_descriptor::Match;
use sample_descriptor::bvh::{BvhNodeParts, BvhParts, Dropped, TriangleBvh};
use sample_descriptor::frames::{FrameKind, Frames};
use sample_descriptor::scales::Level;
use sample_descriptor::zernike::{MOMENTS, Moments};
use sample_engine::codec::{ByteReader, ByteWriter};
use sample_engine::value::FingerprintHasher;
use sample_engine::{Fingerprint, PortValue, Registry, Value};
use sample_mesh::Mesh;

/// Hashes floats by their bits, a block of bytes at a time (the hasher is fastest on long
/// writes).
fn floats(h: &mut FingerprintHasher, values: impl Iterator<Item = f32>) {
    words(h, values.map(f32::to_bits));
}

/// Hashes 32-bit words as little-endian bytes, a block at a time.
pub(crate) fn words(h: &mut FingerprintHasher, values: impl Iterator<Item = u32>) {
    let mut block = Vec::with_capacity(4096);
    for v in values {
        block.extend_from_slice(&v.to_le_bytes());
        if block.len() == 4096 {
            h.write(&block);
            block.clear();
        }
    }
    h.write(&block);
}

fn vec3s(w: &mut ByteWriter, v: &[Vec3]) {
    w.f32s(&v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>());
}

fn read_vec3s(r: &mut ByteReader<'_>) -> Result<Vec<Vec3>, String> {
    let f = r.f32s()?;
    if f.len() % 3 != 0 {
        return Err(format!("{} floats are not triples", f.len()));
    }
    Ok(f.chunks_exact(3).map(Vec3::from_slice).collect())
}

fn optional_vec3s(w: &mut ByteWriter, v: Option<&[Vec3]>) {
    w.u8(u8::from(v.is_some()));
    if let Some(v) = v {
        vec3s(w, v);
    }
}

fn read_optional_vec3s(r: &mut ByteReader<'_>) -> Result<Option<Vec<Vec3>>, String> {
    match r.u8()? {
        0 => Ok(None),
        1 => read_vec3s(r).map(Some),
        b => Err(format!("bad presence byte {b}")),
    }
}

fn encode_mesh(w: &mut ByteWriter, mesh: &Mesh) {
    vec3s(w, mesh.positions());
    w.u32s(&mesh.triangles().iter().flatten().copied().collect::<Vec<u32>>());
    optional_vec3s(w, mesh.normals());
    w.u8(u8::from(mesh.uvs().is_some()));
    if let Some(uv) = mesh.uvs() {
        w.f32s(&uv.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>());
    }
    optional_vec3s(w, mesh.colors());
    w.u64(mesh.fields().len() as u64);
    for (name, f) in mesh.fields() {
        w.str(name).f32s(f);
    }
}

fn decode_mesh(r: &mut ByteReader<'_>) -> Result<Mesh, String> {
    let positions = read_vec3s(r)?;
    let t = r.u32s()?;
    if t.len() % 3 != 0 {
        return Err(format!("{} indices are not triangles", t.len()));
    }
    let triangles = t.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let mut mesh = Mesh::new(positions, triangles).map_err(|e| e.to_string())?;
    mesh.set_normals(read_optional_vec3s(r)?).map_err(|e| e.to_string())?;
    let uvs = match r.u8()? {
        0 => None,
        1 => {
            let f = r.f32s()?;
            if f.len() % 2 != 0 {
                return Err("odd number of UV floats".into());
            }
            Some(f.chunks_exact(2).map(Vec2::from_slice).collect())
        }
        b => return Err(format!("bad presence byte {b}")),
    };
    mesh.set_uvs(uvs).map_err(|e| e.to_string())?;
    mesh.set_colors(read_optional_vec3s(r)?).map_err(|e| e.to_string())?;
    let fields = r.u64()?;
    for _ in 0..fields {
        let name = r.str()?;
        let f = r.f32s()?;
        mesh.set_field(&name, f).map_err(|e| e.to_string())?;
    }
    Ok(mesh)
}

/// Registers how every value type of the catalogue is read back from the persistent cache.
pub(crate) fn register_decoders(registry: &mut Registry) -> Result<(), String> {
    registry.register_decoder(port_type::MESH, MeshValue::decode)?;
    registry.register_decoder(port_type::FRAMES, FramesValue::decode)?;
    registry.register_decoder(port_type::MOMENTS, MomentsValue::decode)?;
    registry.register_decoder(port_type::MATCHES, Matches::decode)?;
    registry.register_decoder(port_type::WRITTEN, Written::decode)?;
    Ok(())
}

/// A mesh on a port.
#[derive(Debug)]
pub struct MeshValue {
    /// The mesh (shared with values derived from it).
    pub mesh: Arc<Mesh>,
    fp: Fingerprint,
}

impl MeshValue {
    /// Wraps a mesh, fingerprinting its content once.
    pub fn new(mesh: Mesh) -> Self {
        let mut h = FingerprintHasher::default();
        floats(&mut h, mesh.positions().iter().flat_map(|p| p.to_array()));
        words(&mut h, mesh.triangles().iter().flatten().copied());
        if let Some(n) = mesh.normals() {
            floats(&mut h, n.iter().flat_map(|p| p.to_array()));
        }
        if let Some(uv) = mesh.uvs() {
            floats(&mut h, uv.iter().flat_map(|p| p.to_array()));
        }
        if let Some(c) = mesh.colors() {
            floats(&mut h, c.iter().flat_map(|p| p.to_array()));
        }
        for (name, f) in mesh.fields() {
            name.hash(&mut h);
            floats(&mut h, f.iter().copied());
        }
        Self {
            mesh: Arc::new(mesh),
            fp: h.finish128(),
        }
    }

    fn decode(bytes: &[u8]) -> Result<Value, String> {
        let mut r = ByteReader::new(bytes);
        let mesh = decode_mesh(&mut r)?;
        r.finish()?;
        Ok(Arc::new(Self::new(mesh)))
    }
}

impl PortValue for MeshValue {
    fn fingerprint(&self) -> Fingerprint {
        self.fp
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        encode_mesh(&mut w, &self.mesh);
        Some(w.finish())
    }
}

/// What heightmaps are cast from: the mesh, its BVH, the grid, and one [`Level`] per scale
/// (eps, frames estimated at that scale, the source vertices).
pub struct FramesValue {
    /// The mesh.
    pub mesh: Arc<Mesh>,
    /// Its fingerprint (frames and BVH follow from it).
    pub mesh_fp: Fingerprint,
    /// The triangle BVH.
    pub bvh: TriangleBvh,
    /// Cells per side.
    pub resolution: usize,
    /// The scales, finest first: one for a fixed radius, the ladder otherwise.
    pub levels: Vec<Level>,
}

impl std::fmt::Debug for FramesValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let eps: Vec<f32> = self.levels.iter().map(|l| l.eps).collect();
        write!(
            f,
            "FramesValue({} vertices, eps {:?}, {}x{})",
            self.mesh.vertex_count(),
            eps,
            self.resolution,
            self.resolution
        )
    }
}

impl FramesValue {
    /// The BVH of a mesh with its levels and the grid.
    pub fn new(mesh: Arc<Mesh>, mesh_fp: Fingerprint, levels: Vec<Level>, resolution: usize) -> Self {
        let bvh = TriangleBvh::build(&mesh);
        Self {
            mesh,
            mesh_fp,
            bvh,
            resolution,
            levels,
        }
    }

    /// The level a query chose (by index), or an error naming the mismatch.
    pub fn level(&self, index: usize) -> Result<&Level, String> {
        self.levels.get(index).ok_or_else(|| {
            format!(
                "the matches were found at scale {index}, but the heightmap field has {} scales (is it the same `heightmap` node?)",
                self.levels.len()
            )
        })
    }

    /// The BVH is stored too: reading it is much faster than building it again.
    fn decode(bytes: &[u8]) -> Result<Value, String> {
        let mut r = ByteReader::new(bytes);
        let mesh = decode_mesh(&mut r)?;
        let mesh_fp = Fingerprint(r.u128()?);
        let n = mesh.vertex_count();
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let normal = read_vec3s(&mut r)?;
            let tangent = read_vec3s(&mut r)?;
            let bitangent = read_vec3s(&mut r)?;
            let kind = r
                .bytes()?
                .iter()
                .map(|&k| match k {
                    0 => Ok(FrameKind::Principal),
                    1 => Ok(FrameKind::Fallback),
                    2 => Ok(FrameKind::Invalid),
                    k => Err(format!("bad frame kind {k}")),
                })
                .collect::<Result<Vec<_>, _>>()?;
            let sources = r.u32s()?;
            if [normal.len(), tangent.len(), bitangent.len(), kind.len()] != [n; 4] {
                return Err(format!("frames do not match the mesh's {n} vertices"));
            }
            if sources.iter().any(|&v| v as usize >= n) {
                return Err("a source vertex is out of range".into());
            }
            let frames = Frames {
                normal,
                tangent,
                bitangent,
                kind,
            };
            levels.push(Level::from_parts(eps, frames, sources));
        }
        let resolution = r.u32()? as usize;
        let bvh = decode_bvh(&mut r)?;
        r.finish()?;
        Ok(Arc::new(Self {
            mesh: Arc::new(mesh),
            mesh_fp,
            bvh,
            resolution,
            levels,
        }))
    }
}

fn encode_bvh(w: &mut ByteWriter, bvh: &TriangleBvh) {
    let p = bvh.to_parts();
    let boxes: Vec<f32> = p
        .nodes
        .iter()
        .flat_map(|n| n.min.to_array().into_iter().chain(n.max.to_array()))
        .collect();
    let links: Vec<u32> = p.nodes.iter().flat_map(|n| [n.prim_count, n.first_index]).collect();
    w.f32s(&boxes).u32s(&links);
    w.f32s(
        &p.corners
            .iter()
            .flatten()
            .flat_map(|c| c.to_array())
            .collect::<Vec<f32>>(),
    );
    w.u32s(&p.face);
    for d in [p.dropped.degenerate, p.dropped.huge, p.dropped.duplicate, p.max_depth] {
        w.u64(d as u64);
    }
}

fn decode_bvh(r: &mut ByteReader<'_>) -> Result<TriangleBvh, String> {
    let boxes = r.f32s()?;
    let links = r.u32s()?;
    if boxes.len() % 6 != 0 || boxes.len() / 6 * 2 != links.len() {
        return Err("BVH node arrays disagree".into());
    }
    let nodes = boxes
        .chunks_exact(6)
        .zip(links.chunks_exact(2))
        .map(|(b, l)| BvhNodeParts {
            min: Vec3::from_slice(&b[..3]),
            max: Vec3::from_slice(&b[3..]),
            prim_count: l[0],
            first_index: l[1],
        })
        .collect();
    let c = r.f32s()?;
    if c.len() % 9 != 0 {
        return Err("BVH corners are not triangles".into());
    }
    let corners = c
        .chunks_exact(9)
        .map(|t| {
            [
                Vec3::from_slice(&t[..3]),
                Vec3::from_slice(&t[3..6]),
                Vec3::from_slice(&t[6..]),
            ]
        })
        .collect();
    let face = r.u32s()?;
    let mut counts = [0usize; 4];
    for x in &mut counts {
        *x = usize::try_from(r.u64()?).map_err(|_| "count too large")?;
    }
    TriangleBvh::from_parts(BvhParts {
        nodes,
        corners,
        face,
        dropped: Dropped {
            degenerate: counts[0],
            huge: counts[1],
            duplicate: counts[2],
        },
        max_depth: counts[3],
    })
}

impl PortValue for FramesValue {
    fn fingerprint(&self) -> Fingerprint {
        // Frames and sources follow from the mesh, eps and the sampling (the kinds' versions
        // name the estimators).
        let mut h = FingerprintHasher::default();
        self.mesh_fp.hash(&mut h);
        self.resolution.hash(&mut h);
        for l in &self.levels {
            l.eps.to_bits().hash(&mut h);
            l.sources.len().hash(&mut h);
        }
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        encode_mesh(&mut w, &self.mesh);
        w.u128(self.mesh_fp.0);
        w.u32(self.levels.len() as u32);
        for l in &self.levels {
            w.f32(l.eps);
            vec3s(&mut w, &l.frames.normal);
            vec3s(&mut w, &l.frames.tangent);
            vec3s(&mut w, &l.frames.bitangent);
            let kinds: Vec<u8> = l
                .frames
                .kind
                .iter()
                .map(|k| match k {
                    FrameKind::Principal => 0,
                    FrameKind::Fallback => 1,
                    FrameKind::Invalid => 2,
                })
                .collect();
            w.bytes(&kinds).u32s(&l.sources);
        }
        w.u32(self.resolution as u32);
        encode_bvh(&mut w, &self.bvh);
        Some(w.finish())
    }
}

/// Moments at one scale: per source vertex (from `zernike`) or per vertex (from
/// `region_blur`).
#[derive(Debug, Clone)]
pub struct LevelMoments {
    /// The radius they were computed at.
    pub eps: f32,
    /// The values.
    pub values: Vec<Moments>,
}

/// Descriptors at every scale of a heightmap field (raw moments or blurred).
#[derive(Debug)]
pub struct MomentsValue {
    /// One entry per level, finest first.
    pub levels: Vec<LevelMoments>,
}

impl MomentsValue {
    fn decode(bytes: &[u8]) -> Result<Value, String> {
        let mut r = ByteReader::new(bytes);
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let flat = r.f32s()?;
            if flat.len() % MOMENTS != 0 {
                return Err(format!("{} values are not sets of {MOMENTS}", flat.len()));
            }
            let values = flat
                .chunks_exact(MOMENTS)
                .map(|c| c.try_into().expect("MOMENTS floats"))
                .collect();
            levels.push(LevelMoments { eps, values });
        }
        r.finish()?;
        Ok(Arc::new(Self { levels }))
    }
}

impl PortValue for MomentsValue {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        for l in &self.levels {
            l.eps.to_bits().hash(&mut h);
            l.values.len().hash(&mut h);
            floats(&mut h, l.values.iter().flatten().copied());
        }
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        w.u32(self.levels.len() as u32);
        for l in &self.levels {
            w.f32(l.eps);
            w.f32s(&l.values.iter().flatten().copied().collect::<Vec<f32>>());
        }
        Some(w.finish())
    }
}

/// A query's matches.
#[derive(Debug)]
pub struct Matches {
    /// The query vertex.
    pub query: u32,
    /// The radius of the scale the matches were found at.
    pub eps: f32,
    /// Which level of the heightmap field that is (its frames carry the propagation).
    pub level: u32,
    /// The threshold the matches were cut at (infinite when only k limited them).
    pub tau: f32,
    /// Best first.
    pub matches: Vec<Match>,
}

impl Matches {
    fn decode(bytes: &[u8]) -> Result<Value, String> {
        let mut r = ByteReader::new(bytes);
        let query = r.u32()?;
        let eps = r.f32()?;
        let level = r.u32()?;
        let tau = r.f32()?;
        let n = r.u64()?;
        let mut matches = Vec::new();
        for _ in 0..n {
            matches.push(Match {
                vertex: r.u32()?,
                distance: r.f32()?,
                position: Vec3::new(r.f32()?, r.f32()?, r.f32()?),
                angle: r.f32()?,
                mirrored: r.u8()? != 0,
            });
        }
        r.finish()?;
        Ok(Arc::new(Self {
            query,
            eps,
            level,
            tau,
            matches,
        }))
    }
}

impl PortValue for Matches {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.query.hash(&mut h);
        self.eps.to_bits().hash(&mut h);
        self.level.hash(&mut h);
        self.tau.to_bits().hash(&mut h);
        for m in &self.matches {
            m.vertex.hash(&mut h);
            floats(&mut h, [m.distance, m.angle].into_iter().chain(m.position.to_array()));
            m.mirrored.hash(&mut h);
        }
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        w.u32(self.query).f32(self.eps).u32(self.level).f32(self.tau);
        w.u64(self.matches.len() as u64);
        for m in &self.matches {
            w.u32(m.vertex).f32(m.distance);
            for c in m.position.to_array() {
                w.f32(c);
            }
            w.f32(m.angle).u8(u8::from(m.mirrored));
        }
        Some(w.finish())
    }
}

/// A file a save node wrote.
#[derive(Debug)]
pub struct Written {
    /// Where.
    pub path: PathBuf,
    /// Fingerprint of what was written (the value saved).
    pub content: Fingerprint,
    /// Fingerprint of the file's bytes, to tell whether it is still there as written.
    pub file: Fingerprint,
}

impl Written {
    /// Records a file just written by someone else, reading back its bytes' fingerprint.
    pub fn record(path: PathBuf, content: Fingerprint) -> Result<Self, String> {
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self::of_bytes(path, content, &bytes))
    }

    /// Records a file just written with these bytes (no read back).
    pub fn of_bytes(path: PathBuf, content: Fingerprint, bytes: &[u8]) -> Self {
        Self {
            path,
            content,
            file: sample_engine::fingerprint_of(bytes),
        }
    }

    fn decode(bytes: &[u8]) -> Result<Value, String> {
        let mut r = ByteReader::new(bytes);
        let path = PathBuf::from(r.str()?);
        let content = Fingerprint(r.u128()?);
        let file = Fingerprint(r.u128()?);
        r.finish()?;
        Ok(Arc::new(Self { path, content, file }))
    }
}

impl PortValue for Written {
    fn fingerprint(&self) -> Fingerprint {
        self.content
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        w.str(self.path.to_str()?).u128(self.content.0).u128(self.file.0);
        Some(w.finish())
    }
    /// The file is still there with the bytes written (someone may have deleted or edited it).
    fn still_valid(&self) -> bool {
        std::fs::read(&self.path).is_ok_and(|b| sample_engine::fingerprint_of(&b[..]) == self.file)
    }
}
