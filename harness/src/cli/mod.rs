//! One module per subcommand: its clap `Args` and its `run`.

/// `print!` for what a command reports on stdout ([`write_stdout`]): a reader that has gone away
/// (`harness run s.toml | head -1`) ends the output quietly instead of a panic.
macro_rules! out {
    ($($arg:tt)*) => { $crate::cli::write_stdout(format_args!($($arg)*)) };
}

/// `println!` through [`out!`].
macro_rules! outln {
    () => { $crate::cli::write_stdout(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

pub mod bench;
pub mod daq_emulator;
pub mod excite;
pub mod export_ssp;
pub mod fmu_host;
pub mod identify;
pub mod merge;
pub mod package;
pub mod paper;
pub mod plant_args;
pub mod robust;
pub mod run;
pub mod simulate;
pub mod tune;

pub use crate::util::Stopped;

/// An error and its causes on one line, each cause once: a context that already quotes its cause
/// (`cannot open x: No such file or directory (os error 2)`) is not followed by the cause again.
pub fn error_chain(e: &anyhow::Error) -> String {
    crate::util::error_text(e.as_ref())
}

/// Environment variable: when set, the harness prints its peak resident memory (VmHWM of
/// /proc/self/status) to stderr as its last line, `peak RSS: N kB` (the memory-bound tests read it).
pub const PEAK_RSS_ENV: &str = "HARNESS_REPORT_PEAK_RSS";

/// VmHWM of /proc/self/status in kB (peak resident set size), if the system has it.
pub fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Print the peak RSS line when [`PEAK_RSS_ENV`] is set.
pub fn report_peak_rss() {
    if std::env::var_os(PEAK_RSS_ENV).is_some() {
        match peak_rss_kb() {
            Some(kb) => eprintln!("peak RSS: {kb} kB"),
            None => eprintln!("peak RSS: unknown (no VmHWM in /proc/self/status)"),
        }
    }
}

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

/// The range of `--call-timeout`: below a millisecond a busy machine's scheduling alone looks like
/// a hang; above a day it is no timeout.
pub const MIN_CALL_TIMEOUT_S: f64 = 1e-3;
pub const MAX_CALL_TIMEOUT_S: f64 = 86_400.0;

/// A `--call-timeout` in seconds, checked against its range (isolated or in process).
pub fn call_timeout_of(s: f64) -> anyhow::Result<std::time::Duration> {
    if (MIN_CALL_TIMEOUT_S..=MAX_CALL_TIMEOUT_S).contains(&s) {
        Ok(std::time::Duration::from_secs_f64(s))
    } else {
        anyhow::bail!(
            "--call-timeout must be between {MIN_CALL_TIMEOUT_S} and {MAX_CALL_TIMEOUT_S} seconds (a day), got {s}"
        )
    }
}

impl IsolateArgs {
    /// Make every FMU this process loads from now on isolated, when asked.
    pub fn apply(&self) -> anyhow::Result<()> {
        if !self.isolate {
            return Ok(());
        }
        let call_timeout = match self.call_timeout {
            None => crate::fmu::ISOLATED_CALL_TIMEOUT,
            Some(s) => call_timeout_of(s)?,
        };
        crate::fmu::set_process_isolation(Some(crate::fmu::Isolation {
            call_timeout,
            exe: crate::fmu::host::harness_exe(),
        }));
        Ok(())
    }
}

/// Write to stdout. Commands print after their result is written, so a closed stdout (EPIPE: the
/// reader exited) only means nobody reads the summary: it is dropped, quietly, and the command
/// ends as it would have (`println!` panics there, exit 101). Another write error is one warning.
pub fn write_stdout(args: std::fmt::Arguments) {
    use std::sync::atomic::{AtomicBool, Ordering};
    static CLOSED: AtomicBool = AtomicBool::new(false);
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut o = std::io::stdout().lock();
    if let Err(e) = std::io::Write::write_fmt(&mut o, args) {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("warning: cannot write to stdout: {e}");
        }
    }
}
