//! `harness daq_emulator` (placeholder until implemented).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`daq_emulator` is not implemented yet")
}
