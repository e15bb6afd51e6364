//! Zernike moments of heightmaps (paper section 3.2, equations 1-4): the 25 polynomials of
//! order n <= 8 with m >= 0 and n - m even, sampled once per resolution on the cell centres
//! inside the unit disc, and every heightmap projected as one batched dense product
//! (heightmaps x basis, an sgemm). The magnitudes `|z_nm|` do not change when the heightmap
//! rotates about the normal (a rotation by phi multiplies `z_nm` by `e^{-i m phi}`).
//!
//! Normalisation: `z_nm = (n + 1) / pi * sum over disc cells of conj(V_nm) f * dA`, equation
//! (4) of the paper with the cell area `dA = (2 / resolution)^2` included, so that the moments
//! approximate the continuous integral of equation (3) and do not depend on the resolution.

use rayon::prelude::*;

use crate::heightmap::Grid;

/// Highest polynomial order.
pub const MAX_ORDER: u32 = 8;
/// Number of moments: (n, m) with 0 <= m <= n <= 8 and n - m even.
pub const MOMENTS: usize = 25;

/// A descriptor: one value per moment.
pub type Moments = [f32; MOMENTS];

/// The (n, m) pairs in the order moments are stored: by order, then repetition.
pub fn orders() -> [(u32, u32); MOMENTS] {
    let mut out = [(0, 0); MOMENTS];
    let mut k = 0;
    for n in 0..=MAX_ORDER {
        for m in (n % 2..=n).step_by(2) {
            out[k] = (n, m);
            k += 1;
        }
    }
    out
}

fn factorial(n: u32) -> f64 {
    (1..=n).map(f64::from).product()
}

/// The radial polynomial R_n^m(rho) (paper equation 2).
pub fn radial(n: u32, m: u32, rho: f64) -> f64 {
    (0..=(n - m) / 2)
        .map(|s| {
            let sign = if s % 2 == 0 { 1.0 } else { -1.0 };
            sign * factorial(n - s) / (factorial(s) * factorial((n + m) / 2 - s) * factorial((n - m) / 2 - s))
                * rho.powi((n - 2 * s) as i32)
        })
        .sum()
}

/// The sampled basis for one grid: `cells x 50` (real and imaginary parts of the scaled
/// `conj(V_nm)` for each of the 25 moments), zero outside the disc.
#[derive(Clone, Debug)]
pub struct Basis {
    cells: usize,
    matrix: Vec<f32>,
}

/// Rows per dense product: fixed, so that results do not depend on the thread count.
const ROWS_PER_TASK: usize = 512;

impl Basis {
    /// Samples the 25 polynomials on the grid's cell centres inside the disc.
    pub fn new(grid: &Grid) -> Self {
        let cells = grid.cells();
        let area = f64::from(grid.cell_width()).powi(2);
        let mut matrix = vec![0f32; cells * 2 * MOMENTS];
        for k in 0..cells {
            if !grid.in_disc(k) {
                continue;
            }
            let c = grid.centre(k).as_dvec2();
            let (rho, theta) = (c.length(), c.y.atan2(c.x));
            for (q, &(n, m)) in orders().iter().enumerate() {
                let scale = f64::from(n + 1) / std::f64::consts::PI * area * radial(n, m, rho);
                let phase = f64::from(m) * theta;
                // conj(e^{i m theta}) = cos(m theta) - i sin(m theta)
                matrix[k * 2 * MOMENTS + 2 * q] = (scale * phase.cos()) as f32;
                matrix[k * 2 * MOMENTS + 2 * q + 1] = (-scale * phase.sin()) as f32;
            }
        }
        Self { cells, matrix }
    }

    /// The complex moments of `count` heightmaps laid end to end: `count x 50` values
    /// (real, imaginary) per moment.
    pub fn complex_moments(&self, heightmaps: &[f32]) -> Vec<f32> {
        assert_eq!(heightmaps.len() % self.cells, 0, "heightmaps must be whole");
        let count = heightmaps.len() / self.cells;
        let width = 2 * MOMENTS;
        let mut out = vec![0f32; count * width];
        out.par_chunks_mut(ROWS_PER_TASK * width)
            .zip(heightmaps.par_chunks(ROWS_PER_TASK * self.cells))
            .for_each(|(c, h)| sgemm(h.len() / self.cells, self.cells, width, h, &self.matrix, c));
        out
    }

    /// Moments as the descriptor uses them: magnitudes, or with `signed_m0` the signed real
    /// value for m = 0 (so a bump and the same dent differ).
    pub fn project(&self, heightmaps: &[f32], signed_m0: bool) -> Vec<Moments> {
        let complex = self.complex_moments(heightmaps);
        let ms = orders();
        complex
            .par_chunks(2 * MOMENTS)
            .map(|row| {
                let mut z = [0f32; MOMENTS];
                for (q, &(_, m)) in ms.iter().enumerate() {
                    let (re, im) = (row[2 * q], row[2 * q + 1]);
                    z[q] = if signed_m0 && m == 0 {
                        re
                    } else {
                        (re * re + im * im).sqrt()
                    };
                }
                z
            })
            .collect()
    }
}

/// C = A B for row-major A (m x k), B (k x n), C (m x n), through matrixmultiply's kernels.
#[allow(unsafe_code)]
fn sgemm(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    // SAFETY: the assertion above guarantees every row-major access stays inside the slices,
    // and `c` is borrowed mutably and does not alias `a` or `b`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            k as isize,
            1,
            b.as_ptr(),
            n as isize,
            1,
            0.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_25_moments() {
        let o = orders();
        assert_eq!(o[0], (0, 0));
        assert_eq!(o[24], (8, 8));
        assert!(o.iter().all(|&(n, m)| m <= n && (n - m) % 2 == 0));
    }

    #[test]
    fn radial_polynomials_match_known_forms() {
        for rho in [0.0, 0.3, 0.7, 1.0] {
            assert!((radial(2, 0, rho) - (2.0 * rho * rho - 1.0)).abs() < 1e-12);
            assert!((radial(4, 2, rho) - (4.0 * rho.powi(4) - 3.0 * rho * rho)).abs() < 1e-12);
            assert!((radial(3, 1, rho) - (3.0 * rho.powi(3) - 2.0 * rho)).abs() < 1e-12);
        }
        assert!((radial(8, 0, 1.0) - 1.0).abs() < 1e-12, "R_n^m(1) = 1");
    }

    /// The discrete basis is close to orthogonal: the projection of V_pq onto V_nm is close
    /// to 1 when they are the same polynomial and to 0 otherwise.
    #[test]
    fn discrete_basis_is_close_to_orthogonal() {
        for (res, tolerance) in [(16, 0.35), (64, 0.08)] {
            let grid = Grid::new(res);
            let basis = Basis::new(&grid);
            let mut worst = 0f64;
            for (a, &(n, m)) in orders().iter().enumerate() {
                // The real part of V_nm as a heightmap: its moment (n, m) is 1/2 in magnitude
                // for m > 0 (half of cos lands on e^{+im}, half on e^{-im}) and 1 for m = 0.
                let hm: Vec<f32> = (0..grid.cells())
                    .map(|k| {
                        let c = grid.centre(k).as_dvec2();
                        if !grid.in_disc(k) {
                            return 0.0;
                        }
                        (radial(n, m, c.length()) * (f64::from(m) * c.y.atan2(c.x)).cos()) as f32
                    })
                    .collect();
                let z = basis.complex_moments(&hm);
                for (b, &(_, m2)) in orders().iter().enumerate() {
                    let mag = f64::from(z[2 * b]).hypot(f64::from(z[2 * b + 1]));
                    let expected = if a == b { if m == 0 { 1.0 } else { 0.5 } } else { 0.0 };
                    let _ = m2;
                    worst = worst.max((mag - expected).abs());
                }
            }
            assert!(worst < tolerance, "resolution {res}: worst deviation {worst}");
        }
    }
}
