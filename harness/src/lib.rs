//! The harness library: FMU import and the co-simulation master, the paper's experiments,
//! the hardware-in-the-loop adapter and model identification.
pub mod cli;
