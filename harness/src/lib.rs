//! The harness library: FMU import and the co-simulation master, the paper's experiments,
//! the hardware-in-the-loop adapter and model identification.
pub mod cli;
pub mod params;
pub mod util;
pub mod fmu;
pub mod master;
pub mod record;
pub mod closed_loop;
pub mod endpoint;
pub mod hil;
pub mod identify;
pub mod excite;
pub mod ssp;
pub mod scenario;
pub mod paper;
pub mod bench;
