//! `NeighboursValue`: the k nearest neighbours in feature space of every candidate centre, at
//! every scale (`sample_descriptor::knn`).

use super::*;
use sample_descriptor::knn::Neighbours;
use sample_engine::CodecError;

/// The neighbour lists of every level, finest first.
#[derive(Debug)]
pub struct NeighboursValue {
    /// One entry per level.
    pub levels: Vec<Neighbours>,
}

impl NeighboursValue {
    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let k = r.u32()? as usize;
            let separation = r.f32()?;
            let centres = r.u32s()?;
            let vertices = r.u32s()?;
            let distances = r.f32s()?;
            if k == 0 || vertices.len() != centres.len() * k || distances.len() != vertices.len() {
                return Err(format!(
                    "{} neighbours and {} distances for {} centres of {k}",
                    vertices.len(),
                    distances.len(),
                    centres.len()
                )
                .into());
            }
            let lists = vertices.into_iter().zip(distances).collect();
            levels.push(Neighbours {
                eps,
                k,
                separation,
                centres,
                lists,
            });
        }
        r.finish()?;
        Ok(Arc::new(Self { levels }))
    }
}

impl PortValue for NeighboursValue {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.levels.len().hash(&mut h);
        for l in &self.levels {
            floats(&mut h, [l.eps, l.separation].into_iter());
            l.k.hash(&mut h);
            words(&mut h, l.centres.iter().copied());
            words(&mut h, l.lists.iter().flat_map(|&(v, d)| [v, d.to_bits()]));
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
        w.u32(self.levels.len() as u32);
        for l in &self.levels {
            let vertices: Vec<u32> = l.lists.iter().map(|&(v, _)| v).collect();
            let distances: Vec<f32> = l.lists.iter().map(|&(_, d)| d).collect();
            w.f32(l.eps).u32(l.k as u32).f32(l.separation);
            w.u32s(&l.centres).u32s(&vertices).f32s(&distances);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Encoded and decoded, the lists are the same (padding included), and a truncated or
    /// inconsistent encoding is refused.
    #[test]
    fn neighbours_round_trip_through_their_encoding() {
        let level = Neighbours {
            eps: 0.5,
            k: 2,
            separation: 0.5,
            centres: vec![3, 7, 9],
            lists: vec![
                (7, 0.1),
                (9, 0.2),
                (3, 0.1),
                (u32::MAX, f32::INFINITY),
                (3, 0.3),
                (7, 0.4),
            ],
        };
        let value = NeighboursValue { levels: vec![level] };
        let bytes = value.encode().unwrap();
        let back = super::decode_all(NeighboursValue::decode, &bytes).unwrap();
        let back = back.as_any().downcast_ref::<NeighboursValue>().unwrap();
        assert_eq!(back.levels, value.levels);
        assert_eq!(back.fingerprint(), value.fingerprint());
        assert!(super::decode_all(NeighboursValue::decode, &bytes[..bytes.len() - 4]).is_err());
        let mut wrong = value.levels.clone();
        wrong[0].k = 3;
        let bad = NeighboursValue { levels: wrong }.encode().unwrap();
        assert!(super::decode_all(NeighboursValue::decode, &bad).is_err());
    }
}
