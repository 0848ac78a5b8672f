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

/// A command that ran and stopped early (interrupted, a fault): what was kept, and the exit
/// status (130 for SIGINT, 143 for SIGTERM, 1 for a fault). `main` prints the one line and exits
/// with the code, after everything was dropped (unpack directories removed).
#[derive(Debug)]
pub struct Stopped {
    pub code: i32,
    pub message: String,
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Stopped {}
