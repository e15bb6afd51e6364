//! Edits made once on an exemplar, as per-vertex displacement vectors in the exemplar's local
//! frame (so that they can be carried onto every match): procedural ones (a Gaussian extrusion
//! and a crater, the paper's Fig. 8) and the difference between a mesh and an edited copy.

use glam::Vec3;

use crate::patch::Patch;
use crate::transfer::Frame;

/// A procedural displacement profile over the geodesic distance `r` from the centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Profile {
    /// `height * exp(-r^2 / (2 (radius/2)^2))`: a smooth bump (negative height: a dent).
    Gaussian,
    /// A raised rim at `radius * 0.7` around a bowl: `height * (rim(r) - 0.8 bowl(r))`.
    Crater,
}

impl Profile {
    /// The displacement along the normal at distance `r`.
    pub fn height(self, r: f32, radius: f32, height: f32) -> f32 {
        match self {
            Profile::Gaussian => {
                let s = radius / 2.0;
                height * (-r * r / (2.0 * s * s)).exp()
            }
            Profile::Crater => {
                let rim_at = 0.7 * radius;
                let rim_width = 0.15 * radius;
                let bowl_width = 0.35 * radius;
                let rim = (-(r - rim_at).powi(2) / (2.0 * rim_width * rim_width)).exp();
                let bowl = (-r * r / (2.0 * bowl_width * bowl_width)).exp();
                height * (rim - 0.8 * bowl)
            }
        }
    }
}

/// Per patch vertex, the displacement `profile(r) * n` along the vertex normal, as local
/// components in `frame` (3 floats per vertex).
pub fn procedural(
    patch: &Patch,
    normals: &[Vec3],
    frame: &Frame,
    profile: Profile,
    radius: f32,
    height: f32,
) -> Vec<f32> {
    patch
        .vertices
        .iter()
        .zip(&patch.distance)
        .flat_map(|(&v, &r)| {
            let d = normals[v as usize] * profile.height(r, radius, height);
            frame.vector_to_local(d).to_array()
        })
        .collect()
}

/// Per patch vertex, `edited - original` as local components in `frame`.
pub fn difference(patch: &Patch, original: &[Vec3], edited: &[Vec3], frame: &Frame) -> Vec<f32> {
    patch
        .vertices
        .iter()
        .flat_map(|&v| {
            frame
                .vector_to_local(edited[v as usize] - original[v as usize])
                .to_array()
        })
        .collect()
}
