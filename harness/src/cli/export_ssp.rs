//! `harness export_ssp` (placeholder until implemented).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`export_ssp` is not implemented yet")
}
