//! # imm-control
//!
//! Optimal robust tracking control of the injection axis of an injection molding machine
//! (servo-motor-driven gear pump feeding a hydraulic cylinder), after *Optimal Robust Tracking
//! Control of Injection Velocity in an Injection Molding Machine*, Mathematics 2023, 11(12), 2619.
//!
//! This facade re-exports the workspace crates:
//! - [`core`]: the `no_std`, allocation-free core (plant, RK4, Jacobians, Riccati solver,
//!   controller, references), which drive firmware links;
//! - [`sim`] (feature `sim`, on by default): the std simulator (scenarios, closed loop, metrics,
//!   MCAP logging).
#![forbid(unsafe_code)]

pub use imm_core as core;
#[cfg(feature = "sim")]
pub use imm_sim as sim;

/// The README's Rust example, compiled and run as a doctest (`cargo test --doc -p imm-control`)
/// so that the code a newcomer copies from the README keeps building and passing.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
