//! `MomentsValue`: descriptors per scale, raw (from `zernike`) or blurred (from `region_blur`).

use super::*;
use sample_engine::CodecError;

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
    pub(super) fn decode(bytes: &[u8]) -> Result<Value, CodecError> {
        let mut r = ByteReader::new(bytes);
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let flat = r.f32s()?;
            if flat.len() % MOMENTS != 0 {
                return Err(format!("{} values are not sets of {MOMENTS}", flat.len()).into());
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
