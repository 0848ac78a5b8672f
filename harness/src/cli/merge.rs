//! `harness merge --out DIR SHARD_DIR...`: join the shards of a `harness robust --shard K/N` study
//! into the unsharded result, byte for byte ([`crate::experiment::study::merge`]).
use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory of the joined study
    #[arg(long)]
    pub out: PathBuf,
    /// The shard directories (every K of 0..N once)
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    // A Ctrl-C mid-merge must not kill the process between the partial directory and its rename
    // (leaving it behind): the merge stops at its next check and removes its partial directory,
    // or, once complete, the signal is the exit status.
    let _signals = crate::runtime::safety::SignalGuard::install();
    let sum = crate::experiment::study::merge(&args.out, &args.shards)?;
    if let Some(sig) = crate::runtime::safety::SignalGuard::pending() {
        return Err(super::Stopped {
            code: 128 + sig,
            message: format!(
                "merge: interrupted ({}) after the merge was complete: the study is in {}",
                crate::endpoint::signal_name(sig),
                args.out.display()
            ),
        }
        .into());
    }
    for s in &sum {
        outln!("  {}", s.line());
    }
    outln!("merged {} shards into {}", args.shards.len(), args.out.display());
    Ok(())
}
