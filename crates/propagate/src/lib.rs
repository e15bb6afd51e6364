//! Propagation (paper sections 4.3 and 5): an operation done once on an exemplar region is
//! replicated onto every similar region.
//!
//! - [`patch`]: the exemplar region, vertices within a geodesic radius, checked to be a
//!   topological disc.
//! - [`mvc`]: Floater's mean value parameterization of a disc patch (faer's sparse LU).
//! - [`edits`]: displacement fields made on the exemplar: procedural, or an edited copy's
//!   difference.
//! - [`transfer`]: local frames at each match, turned by alpha and mirrored when flagged; every
//!   target vertex's source on the exemplar; interpolation of any per-vertex field.
//!
//! Plain functions over a `Mesh`: no IO, no engine.

pub mod edits;
pub mod mvc;
pub mod patch;
pub mod transfer;

#[cfg(test)]
mod tests;
