//! The harness library: FMU import and the co-simulation master, the paper's experiments,
//! the hardware-in-the-loop adapter and model identification.
pub mod bench;
pub mod chart;
pub mod cli;
pub mod cosim;
pub mod endpoint;
pub mod excite;
pub mod experiment;
pub mod fmu;
pub mod hil;
pub mod identify;
pub mod package;
pub mod paper;
pub mod params;
pub mod record;
pub mod runtime;
pub mod ssp;
pub mod util;
