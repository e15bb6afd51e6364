//! `Matches`: a query's result, with the scale it was found at.

use super::*;
use sample_engine::CodecError;

/// A query's matches.
#[derive(Debug)]
pub struct Matches {
    /// The query vertex.
    pub query: u32,
    /// Where the query vertex is (mesh units).
    pub query_position: Vec3,
    /// The point the query was given as, when it was given by position (mesh units).
    pub query_point: Option<Vec3>,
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
    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let query = r.u32()?;
        let query_position = Vec3::new(r.f32()?, r.f32()?, r.f32()?);
        let query_point = match r.u8()? {
            0 => None,
            _ => Some(Vec3::new(r.f32()?, r.f32()?, r.f32()?)),
        };
        let eps = r.f32()?;
        let level = r.u32()?;
        let tau = r.f32()?;
        let n = r.u64()?;
        let mut matches = Vec::new();
        for _ in 0..n {
            matches.push(decode_match(r)?);
        }
        r.finish()?;
        Ok(Arc::new(Self {
            query,
            query_position,
            query_point,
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
        floats(&mut h, self.query_position.to_array().into_iter());
        match self.query_point {
            None => 0u8.hash(&mut h),
            Some(p) => {
                1u8.hash(&mut h);
                floats(&mut h, p.to_array().into_iter());
            }
        }
        self.eps.to_bits().hash(&mut h);
        self.level.hash(&mut h);
        self.tau.to_bits().hash(&mut h);
        for m in &self.matches {
            hash_match(&mut h, m);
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
        w.u32(self.query);
        for c in self.query_position.to_array() {
            w.f32(c);
        }
        match self.query_point {
            None => {
                w.u8(0);
            }
            Some(p) => {
                w.u8(1);
                for c in p.to_array() {
                    w.f32(c);
                }
            }
        }
        w.f32(self.eps).u32(self.level).f32(self.tau);
        w.u64(self.matches.len() as u64);
        for m in &self.matches {
            encode_match(w, m);
        }
    }
}
