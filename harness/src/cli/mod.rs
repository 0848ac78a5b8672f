//! One module per subcommand: its clap `Args` and its `run`.
pub mod bench;
pub mod daq_emulator;
pub mod excite;
pub mod export_ssp;
pub mod identify;
pub mod package;
pub mod paper;
pub mod run;
pub mod simulate;
