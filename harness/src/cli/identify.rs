//! `harness identify` (placeholder until implemented).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`identify` is not implemented yet")
}
