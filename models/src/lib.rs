//! Physics and control laws of the piezo nanopositioning stage (paper eqs. 5-45), in pure safe Rust:
//! no FFI, no I/O. The FMUs, the harness' direct (no-FMI) loop and the identification all call these.
//!
//! Units throughout (docs/design.md, "Units"): x, e, sigma in µm; u in V at the DAC (0-10 V) before
//! the 15x amplifier; time in s.
#![forbid(unsafe_code)]
pub mod duhem;
pub mod electromech;
pub mod metrics;
pub mod plant;
pub mod rng;
pub mod trajectory;

pub mod adaptive;
pub mod control;
pub mod fal;
pub mod oustaloup;
