//! `Groups`: the repeated regions `repeats` found, each with its scale.

use super::*;
use sample_descriptor::repeats::Group;
use sample_engine::CodecError;

/// Every group of repeated regions of a mesh, largest first.
#[derive(Debug)]
pub struct Groups {
    /// The groups.
    pub groups: Vec<Group>,
}

impl Groups {
    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let n = r.u64()?;
        let mut groups = Vec::new();
        for _ in 0..n {
            let eps = r.f32()?;
            let level = r.u32()?;
            let separation = r.f32()?;
            let count = r.u64()?;
            let mut members = Vec::new();
            for _ in 0..count {
                members.push(decode_match(r)?);
            }
            if members.is_empty() {
                return Err("a group without members".into());
            }
            groups.push(Group {
                eps,
                level,
                separation,
                members,
            });
        }
        r.finish()?;
        Ok(Arc::new(Self { groups }))
    }
}

impl PortValue for Groups {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.groups.len().hash(&mut h);
        for g in &self.groups {
            g.eps.to_bits().hash(&mut h);
            g.level.hash(&mut h);
            g.separation.to_bits().hash(&mut h);
            g.members.len().hash(&mut h);
            for m in &g.members {
                hash_match(&mut h, m);
            }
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
        w.u64(self.groups.len() as u64);
        for g in &self.groups {
            w.f32(g.eps).u32(g.level).f32(g.separation).u64(g.members.len() as u64);
            for m in &g.members {
                encode_match(w, m);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_come_back_from_their_encoding_unchanged_and_a_cut_one_is_refused() {
        let member = |v: u32| Match {
            vertex: v,
            distance: 0.25 * v as f32,
            position: Vec3::new(v as f32, -1.5, 2.0),
            angle: 0.1 * v as f32,
            mirrored: v % 2 == 1,
        };
        let value = Groups {
            groups: vec![
                Group {
                    eps: 0.5,
                    level: 2,
                    separation: 0.5,
                    members: (0..5).map(member).collect(),
                },
                Group {
                    eps: 0.8,
                    level: 3,
                    separation: 1.7,
                    members: vec![member(7), member(9)],
                },
            ],
        };
        let bytes = value.encode().unwrap();
        let back = super::decode_all(Groups::decode, &bytes).unwrap();
        let back = back.as_any().downcast_ref::<Groups>().unwrap();
        assert_eq!(back.groups, value.groups);
        assert_eq!(back.fingerprint(), value.fingerprint());
        assert!(
            super::decode_all(Groups::decode, &bytes[..bytes.len() - 3]).is_err(),
            "a cut entry"
        );
    }
}
