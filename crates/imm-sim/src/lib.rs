//! # imm-sim
//!
//! The std side of imm-control: closed-loop simulation of the injection axis, scenarios,
//! metrics, Monte Carlo sweeps, MCAP logs, and a dynamic-size Riccati solver (faer) that serves
//! any state dimension and cross-checks the fixed-size core solver.
pub mod riccati_dyn;
