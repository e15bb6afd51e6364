//! `FramesValue`: what heightmaps are cast from (the mesh, its BVH, the grid and one level per
//! scale), with the BVH's cache codec.

use super::*;
use rayon::prelude::*;
use sample_engine::{CodecError, NodeError};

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
    /// A mesh's frames: its BVH, levels and grid.
    pub fn with_bvh(
        mesh: Arc<Mesh>,
        mesh_fp: Fingerprint,
        bvh: TriangleBvh,
        levels: Vec<Level>,
        resolution: usize,
    ) -> Self {
        Self {
            mesh,
            mesh_fp,
            bvh,
            resolution,
            levels,
        }
    }

    /// The level a query chose (by index), or an error naming the mismatch.
    pub fn level(&self, index: usize) -> Result<&Level, NodeError> {
        self.levels.get(index).ok_or_else(|| {
            format!(
                "the matches were found at scale {index}, but the heightmap field has {} scales (is it the same `heightmap` node?)",
                self.levels.len()
            )
            .into()
        })
    }

    /// The BVH is stored too: reading it is much faster than building it again.
    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let mesh = decode_mesh(r)?;
        let mesh_fp = Fingerprint(r.u128()?);
        let n = mesh.vertex_count();
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let normal = read_vec3s(r)?;
            let tangent = read_vec3s(r)?;
            let bitangent = match r.u8()? {
                0 if normal.len() == tangent.len() => {
                    normal.par_iter().zip(&tangent).map(|(n, t)| n.cross(*t)).collect()
                }
                0 => return Err("normals and tangents differ in number".into()),
                1 => read_vec3s(r)?,
                b => return Err(format!("bad bitangent flag {b}").into()),
            };
            let kind = r
                .bytes()?
                .iter()
                .map(|&k| match k {
                    0 => Ok(FrameKind::Principal),
                    1 => Ok(FrameKind::Fallback),
                    2 => Ok(FrameKind::Invalid),
                    k => Err(CodecError::Invalid(format!("bad frame kind {k}"))),
                })
                .collect::<Result<Vec<_>, _>>()?;
            let sources = r.u32s()?;
            if [normal.len(), tangent.len(), bitangent.len(), kind.len()] != [n; 4] {
                return Err(format!("frames do not match the mesh's {n} vertices").into());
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
        let bvh = decode_bvh(r)?;
        let levels = levels
            .into_iter()
            .map(|level| match r.u8()? {
                0 => Ok(level),
                1 => {
                    let (vertices, owner) = (r.u32s()?, r.u32s()?);
                    level
                        .with_query_candidates_parts(mesh.positions(), vertices, owner)
                        .map_err(CodecError::Invalid)
                }
                b => Err(format!("bad presence byte {b}").into()),
            })
            .collect::<Result<Vec<_>, CodecError>>()?;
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
    let p = bvh.parts();
    let boxes = p
        .nodes()
        .flat_map(|n| n.min.to_array().into_iter().chain(n.max.to_array()));
    w.f32s_of(6 * p.node_count(), boxes);
    w.u32s_of(
        2 * p.node_count(),
        p.nodes().flat_map(|n| [n.prim_count, n.first_index]),
    );
    w.f32s_of(
        9 * p.corners.len(),
        p.corners.iter().flatten().flat_map(|c| c.to_array()),
    );
    w.u32s(p.face);
    for d in [p.dropped.degenerate, p.dropped.huge, p.dropped.duplicate, p.max_depth] {
        w.u64(d as u64);
    }
}

fn decode_bvh(r: &mut ByteReader<'_>) -> Result<TriangleBvh, CodecError> {
    let boxes = r.f32_arrays::<6>()?.ok_or("BVH boxes are not sets of six")?;
    let links = r.u32s()?;
    if boxes.len() * 2 != links.len() {
        return Err("BVH node arrays disagree".into());
    }
    let nodes = boxes
        .par_iter()
        .zip(links.par_chunks_exact(2))
        .map(|(b, l)| BvhNodeParts {
            min: Vec3::from_slice(&b[..3]),
            max: Vec3::from_slice(&b[3..]),
            prim_count: l[0],
            first_index: l[1],
        })
        .collect();
    drop((boxes, links));
    let corners = r.words_in::<[Vec3; 3]>()?.ok_or("BVH corners are not triangles")?;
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
    .map_err(|e| CodecError::Invalid(e.to_string()))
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
    fn persisted(&self) -> bool {
        true
    }
    fn encode_to(&self, w: &mut ByteWriter<'_>) {
        encode_mesh(w, &self.mesh);
        w.u128(self.mesh_fp.0);
        w.u32(self.levels.len() as u32);
        for l in &self.levels {
            w.f32(l.eps);
            vec3s(w, &l.frames.normal);
            vec3s(w, &l.frames.tangent);
            // Every frame is built right-handed, bitangent = normal x tangent: then the
            // bitangents are left out (a fifth of the entry) and computed again on reading,
            // the same floats. Checked here, to the bit, so an entry never reads back other
            // frames than were written.
            let derived = l
                .frames
                .normal
                .par_iter()
                .zip(&l.frames.tangent)
                .zip(&l.frames.bitangent)
                .all(|((n, t), b)| bits(n.cross(*t)) == bits(*b));
            if derived {
                w.u8(0);
            } else {
                w.u8(1);
                vec3s(w, &l.frames.bitangent);
            }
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
        encode_bvh(w, &self.bvh);
        for l in &self.levels {
            match l.query_candidates_parts() {
                Some((vertices, owner)) => {
                    w.u8(1).u32s(vertices).u32s(owner);
                }
                None => {
                    w.u8(0);
                }
            }
        }
    }
}

/// A vector's bits, for an exact comparison.
fn bits(v: Vec3) -> [u32; 3] {
    v.to_array().map(f32::to_bits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sample_descriptor::fixture::Fixture;
    use sample_descriptor::scales::Sampling;

    /// A level's query voxels come back from the cache entry as they were built, a level
    /// without them stays without, and an entry whose voxels cannot be the level's is refused.
    #[test]
    fn the_query_voxels_are_kept_in_the_cache_entry() {
        let mesh = Fixture::generate(3, 2, 2, 20_000).mesh;
        let adjacency = mesh.vertex_faces();
        let eps = 0.08 * mesh.diagonal();
        let built = Level::new(&mesh, &adjacency, eps, Sampling::Thinned).unwrap();
        built.query_candidates(mesh.positions());
        let plain = Level::new(&mesh, &adjacency, 2.0 * eps, Sampling::Thinned).unwrap();
        let bvh = TriangleBvh::build(&mesh);
        let value = FramesValue::with_bvh(Arc::new(mesh), Fingerprint(7), bvh, vec![built, plain], 16);
        let bytes = value.encode().unwrap();
        let back = super::super::decode_all(FramesValue::decode, &bytes).unwrap();
        let back = back.as_any().downcast_ref::<FramesValue>().unwrap();
        let (vertices, owner) = value.levels[0].query_candidates_parts().unwrap();
        assert!(!vertices.is_empty() && vertices.len() < owner.len());
        assert_eq!(back.levels[0].query_candidates_parts(), Some((vertices, owner)));
        assert_eq!(back.levels[1].query_candidates_parts(), None);
        // Every vertex's voxel one past the last, or the voxels' vertices out of order: refused.
        let level = || Level::from_parts(eps, value.levels[0].frames.clone(), value.levels[0].sources.clone());
        let positions = value.mesh.positions();
        let past = vec![vertices.len() as u32; owner.len()];
        let e = level()
            .with_query_candidates_parts(positions, vertices.to_vec(), past)
            .err()
            .unwrap();
        assert!(e.contains("out of range"), "{e}");
        let reversed: Vec<u32> = vertices.iter().rev().copied().collect();
        assert!(
            level()
                .with_query_candidates_parts(positions, reversed, owner.to_vec())
                .is_err()
        );
        assert!(
            level()
                .with_query_candidates_parts(positions, vertices.to_vec(), owner[1..].to_vec())
                .is_err()
        );
    }

    /// Frames come back from the cache entry bit for bit: right-handed ones with their
    /// bitangents left out of the entry (it is shorter by them) and computed again, others
    /// with their bitangents stored.
    #[test]
    fn frames_read_back_bit_for_bit_with_or_without_their_bitangents() {
        let mesh = Fixture::generate(5, 2, 2, 4000).mesh;
        let adjacency = mesh.vertex_faces();
        let level = Level::new(&mesh, &adjacency, 0.03 * mesh.diagonal(), Sampling::Thinned).unwrap();
        let mut odd = level.frames.clone();
        odd.bitangent[7] = -odd.bitangent[7];
        let odd = Level::from_parts(level.eps, odd, level.sources.clone());
        let encoded = |levels: Vec<Level>| {
            let value = FramesValue::with_bvh(
                Arc::new(mesh.clone()),
                Fingerprint(1),
                TriangleBvh::build(&mesh),
                levels,
                16,
            );
            let bytes = value.encode().unwrap();
            let back = super::super::decode_all(FramesValue::decode, &bytes).unwrap();
            let frames = back.as_any().downcast_ref::<FramesValue>().unwrap().levels[0]
                .frames
                .clone();
            (bytes.len(), value.levels[0].frames.clone(), frames)
        };
        let same = |a: &Frames, b: &Frames| {
            let all = |x: &[Vec3], y: &[Vec3]| x.len() == y.len() && x.iter().zip(y).all(|(p, q)| bits(*p) == bits(*q));
            all(&a.normal, &b.normal)
                && all(&a.tangent, &b.tangent)
                && all(&a.bitangent, &b.bitangent)
                && a.kind == b.kind
        };
        let (short, written, read) = encoded(vec![level]);
        assert!(same(&written, &read), "right-handed frames");
        let (long, written, read) = encoded(vec![odd]);
        assert!(same(&written, &read), "a frame whose bitangent is not normal x tangent");
        assert_eq!(
            long - short,
            8 + 12 * mesh.vertex_count(),
            "the bitangents (and their length) left out"
        );
    }
}
