//! Helpers shared by the unit tests.

use nalgebra::SMatrix;

/// A matrix of uniform entries in `[-1, 1)` from a 64-bit linear congruential generator
/// (Knuth's MMIX constants), advancing `seed`: reproducible random test problems.
pub(crate) fn rnd_matrix<const R: usize, const C: usize>(seed: &mut u64) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|_, _| {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    })
}
