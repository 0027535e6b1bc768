//! The controller-tick case shared by `benches/control.rs` and `examples/riccati_profile.rs`
//! (the profile's `tick_*` modes count the instructions of exactly the benchmark's calls): the
//! paper's tracker at a representative state of vd1 (100 mm/s, mid-stroke), measured states
//! perturbed per call so that no solve repeats the previous one.

use imm_control::core::control::{Design, GainPolicy, RobustTracker};
use imm_control::core::plant::{ImmParams, ImmServo};
use imm_control::core::reference::FlatSample;
use imm_control::core::scalar::Real;
use nalgebra::SVector;

/// The paper's default design with `policy`.
pub fn tracker<T: Real>(policy: GainPolicy) -> RobustTracker<T> {
    let design = Design { policy, ..Design::<T>::paper_default() };
    RobustTracker::new(ImmServo::new(ImmParams::<T>::default()).unwrap(), design).unwrap()
}

/// The flat sample of the tick: 50 mm, 100 mm/s, no acceleration or higher derivatives.
pub fn sample<T: Real>() -> FlatSample<T> {
    let z = T::zero();
    FlatSample { y: [T::of_f64(0.05), T::of_f64(0.1), z, z, z] }
}

/// A measured state near the reference `x`, different every call (`k` counts the calls), so
/// that no Riccati solve is a repeat of the previous one: a sawtooth of 64 calls, below
/// 6.3e-3 rad/s, 63 Pa, 6.3e-6 m and 6.3e-5 m/s.
pub fn perturbed<T: Real>(x: &SVector<T, 4>, k: &mut u32) -> SVector<T, 4> {
    *k = k.wrapping_add(1);
    let d = T::of_f64(f64::from(*k % 64) * 1e-4);
    x + SVector::from([d, d * T::of_f64(1e4), d * T::of_f64(1e-3), d * T::of_f64(1e-2)])
}
