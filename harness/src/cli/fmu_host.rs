//! `harness fmu-host`: one FMU instance served to a master over a shared-memory mailbox (started
//! by `--isolate`; see [`crate::fmu::host`]). Not for direct use.
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub shm: PathBuf,
    #[arg(long)]
    pub fmu: PathBuf,
    #[arg(long)]
    pub instance: String,
    #[arg(long)]
    pub temp_dir: PathBuf,
    #[arg(long)]
    pub logging_on: bool,
    #[arg(long)]
    pub echo_log: bool,
    #[arg(long)]
    pub parent_pid: Option<u32>,
    #[arg(long)]
    pub interface: Option<crate::fmu::Interface>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    // Ctrl-C is for the master (it stops at a step boundary and ends this host).
    crate::runtime::safety::ignore_interrupts();
    crate::fmu::host::serve(&crate::fmu::host::HostArgs {
        shm: a.shm,
        fmu: a.fmu,
        instance: a.instance,
        temp_dir: a.temp_dir,
        logging_on: a.logging_on,
        echo_log: a.echo_log,
        parent_pid: a.parent_pid,
        interface: a.interface,
    })
}
