//! `harness package` (placeholder until implemented).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`package` is not implemented yet")
}
