//! One module per subcommand: its clap `Args` and its `run`.
pub mod bench;
pub mod daq_emulator;
pub mod excite;
pub mod export_ssp;
pub mod fmu_host;
pub mod identify;
pub mod merge;
pub mod package;
pub mod paper;
pub mod robust;
pub mod run;
pub mod simulate;
pub mod tune;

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

/// `--isolate` and `--call-timeout`, for every command that runs FMUs.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct IsolateArgs {
    /// Run each FMU instance in a child process (`harness fmu-host`): a crash, an abort or a hang
    /// in an FMU is reported, with what was recorded kept, instead of taking the harness down.
    /// Results are the same bit for bit.
    #[arg(long)]
    pub isolate: bool,
    /// With --isolate: an FMI call that does not return within this many seconds is a hang, and
    /// its host process is killed (default 10 s)
    #[arg(long, value_name = "SECONDS", requires = "isolate")]
    pub call_timeout: Option<f64>,
}

impl IsolateArgs {
    /// Make every FMU this process loads from now on isolated, when asked.
    pub fn apply(&self) -> anyhow::Result<()> {
        if !self.isolate {
            return Ok(());
        }
        let call_timeout = match self.call_timeout {
            None => crate::fmu::ISOLATED_CALL_TIMEOUT,
            Some(s) if s.is_finite() && s > 0.0 && s < 1e9 => std::time::Duration::from_secs_f64(s),
            Some(s) => anyhow::bail!("--call-timeout must be a positive number of seconds, got {s}"),
        };
        crate::fmu::set_process_isolation(Some(crate::fmu::Isolation {
            call_timeout,
            exe: crate::fmu::host::harness_exe(),
        }));
        Ok(())
    }
}
