//! docs/tuning.md's Slurm job array for `harness robust`, on a real single-node Slurm
//! (`scripts/slurm-test.sh`: munged, slurmctld and slurmd started privately, the docs' job made small
//! by checked substitutions): four array tasks run under Slurm, and `harness merge` of their shards
//! equals the unsharded study byte for byte. setup.sh installs slurm-wlm and munge; a machine without
//! them (or without root or sudo) fails here, it does not skip.
use std::path::Path;
use std::process::Command;

#[test]
fn the_documented_slurm_job_array_runs_and_merges_into_the_unsharded_study() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = Command::new("bash")
        .arg(repo.join("scripts/slurm-test.sh"))
        .env("HARNESS", env!("CARGO_BIN_EXE_harness"))
        .output()
        .expect("bash runs");
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "scripts/slurm-test.sh failed ({:?}):\n{out}\n{err}", o.status);
    assert!(out.contains("ok: 4 array tasks under Slurm, merge of the shards = unsharded study"), "{out}");
    // The four tasks' own Slurm ids: task ids 0-3 of one array job.
    let tasks: Vec<&str> = out.lines().filter(|l| l.trim_start().starts_with("task:")).collect();
    assert_eq!(tasks.len(), 4, "{out}");
}
