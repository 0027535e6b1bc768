//! Fixed-size dense linear-algebra kernels under the Riccati solvers: no allocation, no
//! panic, exactly-sized arrays (one monomorphised size each, compile-time loop bounds),
//! generic over `f32`/`f64`. Each module states its algorithm, accuracy and cost.
//!
//! | module | kernel |
//! |---|---|
//! | `lu` | LU with partial pivoting: inverse, `A X = B`, the elimination record for replays |
//! | `lyapunov` | the packed symmetric Lyapunov operator `Y -> Ac^T Y + Y Ac`: LU, inverse |
//! | `cholesky` | positive-definiteness test by Cholesky with a backward-error margin |
//! | `hessenberg` | Householder reduction to Hessenberg form, reflectors kept |
//! | `schur` | Francis double-shift QR: real Schur form, eigenvalues |
//! | `symeig` | smallest eigenvalue of a symmetric matrix (tridiagonal QL, certified RQI) |
//! | `sylvester` | `1 x 1` / `2 x 2` block Sylvester equations ([`block_sylvester`]) |
//!
//! Public: [`block_sylvester`] (the any-size solver in `imm-sim` builds on it) and
//! [`LyapunovSize`] / [`lyapunov_unknowns`] (the bound of `riccati::Refiner` and
//! `riccati::SolveHints`); the other kernels serve this crate only.

pub(crate) mod cholesky;
pub(crate) mod hessenberg;
pub(crate) mod lu;
pub(crate) mod lyapunov;
pub(crate) mod schur;
pub(crate) mod sylvester;
pub(crate) mod symeig;

pub use lyapunov::{LyapunovSize, lyapunov_unknowns};
pub use sylvester::block_sylvester;
