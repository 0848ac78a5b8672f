//! `harness paper` (placeholder until implemented).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`paper` is not implemented yet")
}
