//! `harness`: the command a user runs first. Each subcommand lives in `harness::cli::<name>`.
use clap::{Parser, Subcommand};
use harness::cli;

#[derive(Parser)]
#[command(name = "harness", version, about = "FMI 2.0 co-simulation master for the piezo stage FMUs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build the FMU cdylibs and write target/fmu/*.fmu
    Package(cli::package::Args),
    /// Simulate one FMU alone in co-simulation (like `fmpy simulate`)
    Simulate(cli::simulate::Args),
    /// Run one scenario file (TOML)
    Run(cli::run::Args),
    /// Run the paper's experiments (Table 2, triangle, loads) and write the report
    Paper(cli::paper::Args),
    /// Tune a controller's parameters for the stage (CMA-ES against a stated cost) -> TUNED.toml
    Tune(cli::tune::Args),
    /// Monte Carlo over uncertain stages: one scenario on N perturbed plants
    Robust(cli::robust::Args),
    /// Join the shards of a `harness robust --shard K/N` study
    Merge(cli::merge::Args),
    /// Closed-loop benchmark: through the FMUs vs the Rust models directly
    Bench(cli::bench::Args),
    /// Write a self-contained SSP for the paper's 1 Hz FOSMC run
    ExportSsp(cli::export_ssp::Args),
    /// Emulated DAQ card: the plant FMU behind emulated converters, over shared memory
    DaqEmulator(cli::daq_emulator::Args),
    /// Identify the Duhem model from measured data
    Identify(cli::identify::Args),
    /// Play an identification excitation through a plant endpoint and record it
    Excite(cli::excite::Args),
    /// Serve one FMU instance to a master over shared memory (started by --isolate)
    #[command(hide = true)]
    FmuHost(cli::fmu_host::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Package(a) => cli::package::run(a),
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::Paper(a) => cli::paper::run(a),
        Command::Tune(a) => cli::tune::run(a),
        Command::Robust(a) => cli::robust::run(a),
        Command::Merge(a) => cli::merge::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::ExportSsp(a) => cli::export_ssp::run(a),
        Command::DaqEmulator(a) => cli::daq_emulator::run(a),
        Command::Identify(a) => cli::identify::run(a),
        Command::Excite(a) => cli::excite::run(a),
        Command::FmuHost(a) => cli::fmu_host::run(a),
    };
    let code = match result {
        Ok(()) => 0,
        Err(e) => match e.downcast_ref::<cli::Stopped>() {
            Some(s) => {
                eprintln!("{s}");
                s.code
            }
            // A command that failed because it was interrupted (a child killed by the same Ctrl-C)
            // still exits as interrupted.
            None => match harness::hil::safety::SignalGuard::pending() {
                Some(sig) => {
                    eprintln!(
                        "interrupted ({}): {}; nothing was kept",
                        harness::endpoint::signal_name(sig),
                        cli::error_chain(&e)
                    );
                    128 + sig
                }
                None => {
                    eprintln!("error: {}", cli::error_chain(&e));
                    1
                }
            },
        },
    };
    cli::report_peak_rss();
    std::process::exit(code);
}
