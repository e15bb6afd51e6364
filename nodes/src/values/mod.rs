//! The values that flow between the catalogue's nodes, each with a content fingerprint and a
//! codec for the persistent cache: one file per value type, the shared codec helpers here.

mod frames;
mod groups;
mod matches;
mod mesh;
mod moments;
mod neighbours;
mod written;

pub use frames::FramesValue;
pub use groups::Groups;
pub use matches::Matches;
pub use mesh::MeshValue;
pub use moments::{LevelMoments, MomentsValue};
pub use neighbours::NeighboursValue;
pub use written::Written;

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
use sample_engine::{CodecError, Fingerprint, PortValue, Registry, RegistryError, Value};
use sample_mesh::Mesh;

/// Hashes floats by their bits, a block of bytes at a time (the hasher is fastest on long
/// writes).
fn floats(h: &mut FingerprintHasher, values: impl Iterator<Item = f32>) {
    words(h, values.map(f32::to_bits));
}

/// [`floats`] of a slice, the same fingerprint: on a little-endian machine the slice's own
/// bytes in one write (a 5M-vertex feature space's 3 GB of descriptors hash at the hasher's
/// speed, not a float at a time).
pub(crate) fn float_slice(h: &mut FingerprintHasher, values: &[f32]) {
    #[cfg(target_endian = "little")]
    h.write(bytemuck::cast_slice(values));
    #[cfg(not(target_endian = "little"))]
    floats(h, values.iter().copied());
}

/// [`words`] of a slice, the same fingerprint, in one write on a little-endian machine.
pub(crate) fn word_slice(h: &mut FingerprintHasher, values: &[u32]) {
    #[cfg(target_endian = "little")]
    h.write(bytemuck::cast_slice(values));
    #[cfg(not(target_endian = "little"))]
    words(h, values.iter().copied());
}

/// [`float_slice`] of the coordinates of vectors (`Vec2`, `Vec3`: plain floats).
pub(crate) fn vector_slice<T: bytemuck::Pod>(h: &mut FingerprintHasher, values: &[T]) {
    float_slice(h, bytemuck::cast_slice(values));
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

/// A match (or a group's member) in the cache's encoding.
fn encode_match(w: &mut ByteWriter, m: &Match) {
    w.u32(m.vertex).f32(m.distance);
    for c in m.position.to_array() {
        w.f32(c);
    }
    w.f32(m.angle).u8(u8::from(m.mirrored));
}

fn decode_match(r: &mut ByteReader<'_>) -> Result<Match, CodecError> {
    Ok(Match {
        vertex: r.u32()?,
        distance: r.f32()?,
        position: Vec3::new(r.f32()?, r.f32()?, r.f32()?),
        angle: r.f32()?,
        mirrored: r.u8()? != 0,
    })
}

/// A match's part of a fingerprint.
fn hash_match(h: &mut FingerprintHasher, m: &Match) {
    m.vertex.hash(h);
    floats(h, [m.distance, m.angle].into_iter().chain(m.position.to_array()));
    m.mirrored.hash(h);
}

fn vec3s(w: &mut ByteWriter, v: &[Vec3]) {
    w.f32s_of(3 * v.len(), v.iter().flat_map(|p| p.to_array()));
}

fn read_vec3s(r: &mut ByteReader<'_>) -> Result<Vec<Vec3>, CodecError> {
    Ok(r.words_in::<Vec3>()?.ok_or("the floats are not triples")?)
}

fn optional_vec3s(w: &mut ByteWriter, v: Option<&[Vec3]>) {
    w.u8(u8::from(v.is_some()));
    if let Some(v) = v {
        vec3s(w, v);
    }
}

fn read_optional_vec3s(r: &mut ByteReader<'_>) -> Result<Option<Vec<Vec3>>, CodecError> {
    match r.u8()? {
        0 => Ok(None),
        1 => read_vec3s(r).map(Some),
        b => Err(format!("bad presence byte {b}").into()),
    }
}

fn encode_mesh(w: &mut ByteWriter, mesh: &Mesh) {
    vec3s(w, mesh.positions());
    w.u32s(mesh.triangles().as_flattened());
    optional_vec3s(w, mesh.normals());
    w.u8(u8::from(mesh.uvs().is_some()));
    if let Some(uv) = mesh.uvs() {
        w.f32s_of(2 * uv.len(), uv.iter().flat_map(|p| p.to_array()));
    }
    optional_vec3s(w, mesh.colors());
    w.u64(mesh.fields().len() as u64);
    for (name, f) in mesh.fields() {
        w.str(name).f32s(f);
    }
}

fn decode_mesh(r: &mut ByteReader<'_>) -> Result<Mesh, CodecError> {
    let positions = read_vec3s(r)?;
    let triangles = r.words_in::<[u32; 3]>()?.ok_or("the indices are not triangles")?;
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
        b => return Err(format!("bad presence byte {b}").into()),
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
pub(crate) fn register_decoders(registry: &mut Registry) -> Result<(), RegistryError> {
    registry.register_decoder(port_type::MESH, MeshValue::decode)?;
    registry.register_decoder(port_type::FRAMES, FramesValue::decode)?;
    registry.register_decoder(port_type::MOMENTS, MomentsValue::decode)?;
    registry.register_decoder(port_type::MATCHES, Matches::decode)?;
    registry.register_decoder(port_type::GROUPS, Groups::decode)?;
    registry.register_decoder(port_type::NEIGHBOURS, NeighboursValue::decode)?;
    registry.register_decoder(port_type::WRITTEN, Written::decode)?;
    Ok(())
}

/// Decodes all of `bytes` with `decode` (the value tests' round trips).
#[cfg(test)]
fn decode_all(decode: fn(&mut ByteReader<'_>) -> Result<Value, CodecError>, bytes: &[u8]) -> Result<Value, CodecError> {
    let mut r = ByteReader::new(bytes);
    let value = decode(&mut r)?;
    r.finish()?;
    Ok(value)
}

#[cfg(test)]
mod fingerprint_tests {
    use super::*;

    /// A slice hashed in one write has the fingerprint it had a float at a time (so cache
    /// entries written before stay valid), over lengths around the block size.
    #[test]
    fn a_float_slice_hashes_as_its_floats_one_at_a_time() {
        for n in [0, 1, 1023, 1024, 1025, 5000] {
            let values: Vec<f32> = (0..n).map(|i| (i as f32).sin() * 1e3).collect();
            let mut one = FingerprintHasher::default();
            floats(&mut one, values.iter().copied());
            let mut slice = FingerprintHasher::default();
            float_slice(&mut slice, &values);
            assert_eq!(one.finish128(), slice.finish128(), "{n} floats");
        }
    }

    /// A mesh's fingerprint written a slice at a time is the one it had a value at a time.
    #[test]
    fn a_mesh_hashes_as_its_values_one_at_a_time() {
        let f = sample_descriptor::fixture::Fixture::generate(3, 2, 2, 3000);
        let mut mesh = f.mesh;
        let n = mesh.vertex_count();
        mesh.set_uvs(Some((0..n).map(|i| glam::Vec2::new(i as f32, 0.5))).map(|u| u.collect()))
            .unwrap();
        mesh.set_colors(Some(vec![glam::Vec3::new(0.1, 0.2, 0.3); n])).unwrap();
        mesh.set_field("weight", (0..n).map(|i| i as f32 * 0.25).collect())
            .unwrap();
        let mut h = FingerprintHasher::default();
        floats(&mut h, mesh.positions().iter().flat_map(|p| p.to_array()));
        words(&mut h, mesh.triangles().iter().flatten().copied());
        floats(&mut h, mesh.uvs().unwrap().iter().flat_map(|p| p.to_array()));
        floats(&mut h, mesh.colors().unwrap().iter().flat_map(|p| p.to_array()));
        for (name, f) in mesh.fields() {
            name.hash(&mut h);
            floats(&mut h, f.iter().copied());
        }
        assert_eq!(MeshValue::new(mesh).fingerprint(), h.finish128());
    }
}
