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
    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let count = r.u32()? as usize;
        let mut levels = Vec::with_capacity(count.min(64));
        for _ in 0..count {
            let eps = r.f32()?;
            let values = r
                .f32_arrays::<MOMENTS>()?
                .ok_or(format!("the values are not sets of {MOMENTS}"))?;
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
            float_slice(&mut h, l.values.as_flattened());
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
            w.f32(l.eps);
            w.f32s(l.values.as_flattened());
        }
    }
}
