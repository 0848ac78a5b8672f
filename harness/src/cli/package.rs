//! `harness package [--params PARAMS.toml] [--controller-params TUNED.toml]`: build the FMU cdylibs and
//! write target/fmu/<id>.fmu (FMI 2.0) and target/fmu3/<id>.fmu, target/fmu3/StageControllerSE.fmu
//! (FMI 3.0 Co-Simulation and Scheduled Execution, from the same binaries).
//!
//! modelDescription.xml and documentation/index.html come from the very binary being packaged (its
//! `fmi_export_model_description` symbol renders the variable table), so an FMU cannot ship a description
//! that disagrees with its code. With `--params`, the identified values become the start values in the XML
//! and `resources/start_values.txt`, which the FMU applies at fmi2Instantiate. With `--controller-params`,
//! the `[controller]` table of a TUNED.toml (`harness tune`) becomes the StageController's start values the
//! same way (enumeration items by name or number).
use anyhow::Result;
use std::path::PathBuf;

pub use crate::package::{default_fmu3_dir, fmi3_interfaces};
pub use crate::util::{default_fmu_dir, target_dir, FMUS};

#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Identified stage parameters: both FMUs carry them as defaults
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// A TUNED.toml (`harness tune`): its [controller] table becomes the StageController's start values
    #[arg(long, value_name = "TUNED.toml")]
    pub controller_params: Option<PathBuf>,
    /// Output directory (default: <target>/fmu)
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Output directory of the FMI 3.0 FMUs (default: <target>/fmu3 without --out-dir; with --out-dir
    /// and without this option, no FMI 3.0 FMUs are written)
    #[arg(long, value_name = "DIR")]
    pub fmi3_out_dir: Option<PathBuf>,
    /// Build in debug mode instead of release
    #[arg(long)]
    pub debug: bool,
    /// Do not run cargo; package the libraries already built
    #[arg(long)]
    pub no_build: bool,
    /// Accept --params with an unstable stage (a0 >= 0), which is otherwise an error
    #[arg(long, requires = "params")]
    pub allow_unstable: bool,
}

impl Args {
    pub fn options(&self) -> crate::package::Options {
        crate::package::Options {
            params: self.params.clone(),
            controller_params: self.controller_params.clone(),
            out_dir: self.out_dir.clone(),
            fmi3_out_dir: self.fmi3_out_dir.clone(),
            debug: self.debug,
            no_build: self.no_build,
            allow_unstable: self.allow_unstable,
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    for path in package(&args)? {
        outln!("wrote {}", path.display());
    }
    Ok(())
}

/// Build (unless `no_build`) and package every FMU; returns the written paths.
pub fn package(args: &Args) -> Result<Vec<PathBuf>> {
    crate::package::package(&args.options())
}
