//! The experiment layer: what a user describes (a scenario file, or an SSP) and how it becomes a
//! run of the co-simulation core.
//!
//! - [`scenario`]: the scenario file's schema and its parsing;
//! - [`prepare`]: a scenario checked against its FMUs, SSP and command line, as a system and the
//!   run's settings;
//! - [`run`]: one prepared scenario through [`crate::cosim`], its summary (metrics.json) and files;
//! - [`metrics`]: the tuning cost of a run (normalised error, chattering and saturation penalties,
//!   the failure rule) and quantiles;
//! - [`tune`]: `harness tune`, the optimiser over the controller's parameters and TUNED.toml;
//! - [`robust`]: Monte Carlo over uncertain stages (`harness robust`, shards); [`study`]: its
//!   files streamed at any size, and `harness merge`.
pub mod metrics;
pub mod prepare;
pub mod robust;
pub mod run;
pub mod scenario;
pub mod stage;
pub mod stats;
pub mod study;
pub mod tune;
pub mod uncertainty;

pub use prepare::{enumeration_items, parameter_value, prepare, set_param, LoadedFmus, Part, Prepared};
pub use run::{hil_summary, report_json, run_prepared, write_run_files, RunOptions, RunOutput, RunSummary};
pub use scenario::{MetricWindow, ReferenceSpec, Scenario, LOOP_COLUMNS};

use std::path::Path;

/// Whether `path` is an SSP: named `.ssp`, or a zip archive (what every SSP is).
pub fn is_ssp(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ssp"))
        || std::fs::File::open(path)
            .ok()
            .and_then(|mut f| {
                let mut magic = [0u8; 4];
                std::io::Read::read_exact(&mut f, &mut magic).ok()?;
                Some(magic == *b"PK\x03\x04")
            })
            .unwrap_or(false)
}

/// A scenario for a path: a TOML scenario file, or an `.ssp` (run as it is: its components,
/// connections, parameters, step, stop time and scheme, every input and output recorded).
pub fn load_scenario_or_ssp(path: &Path) -> anyhow::Result<Scenario> {
    let is_ssp = is_ssp(path);
    if is_ssp {
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut s = Scenario::new(1.0, &base);
        s.duration = None;
        s.fmu.ssp = Some(path.file_name().map(std::path::PathBuf::from).unwrap_or_else(|| path.to_path_buf()));
        s.name = path.file_stem().map(|n| n.to_string_lossy().into_owned());
        s.origin = path.display().to_string();
        Ok(s)
    } else {
        Scenario::load(path)
    }
}
