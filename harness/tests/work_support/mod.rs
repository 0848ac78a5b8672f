//! Test support: a working directory with its own TMPDIR (FMU unpack directories go there), and
//! the `harness` command run in it as a user runs it.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

pub struct Work {
    _tmp: tempfile::TempDir,
    pub dir: PathBuf,
    pub tmpdir: PathBuf,
}

impl Work {
    pub fn new() -> Work {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("work");
        let tmpdir = tmp.path().join("tmp");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::create_dir_all(&tmpdir).unwrap();
        Work { _tmp: tmp, dir, tmpdir }
    }

    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    pub fn write(&self, rel: &str, text: &str) -> PathBuf {
        let p = self.path(rel);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// `harness ARGS` in the working directory, with its own TMPDIR.
    pub fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_harness"));
        c.current_dir(&self.dir).env("TMPDIR", &self.tmpdir).env_remove("HARNESS_COMEDI_LIB").args(args);
        c
    }

    pub fn harness(&self, args: &[&str]) -> Output {
        self.cmd(args).output().unwrap()
    }

    /// A command that must succeed.
    pub fn run(&self, args: &[&str]) -> Output {
        let o = self.harness(args);
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        o
    }

    pub fn spawn(&self, args: &[&str]) -> Child {
        self.cmd(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
    }

    /// Every file under the working directory (relative, sorted), and the temp dir's entries.
    pub fn snapshot(&self) -> (Vec<String>, Vec<String>) {
        (list(&self.dir), list(&self.tmpdir))
    }

    /// Run a command that must fail: exit 1, every needle in stderr, nothing written anywhere.
    pub fn refused(&self, args: &[&str], needles: &[&str]) -> String {
        let before = self.snapshot();
        let o = self.harness(args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{args:?} must fail with status 1\n{err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: `{n}` missing from:\n{err}");
        }
        assert!(err.starts_with("error: "), "{args:?}: one error line:\n{err}");
        assert_eq!(self.snapshot(), before, "{args:?} wrote or left files");
        err
    }

    /// Nothing left in the private temp dir: the FMUs' unpack directories were removed.
    pub fn assert_temp_clean(&self) {
        let left: Vec<_> = std::fs::read_dir(&self.tmpdir).unwrap().flatten().map(|e| e.file_name()).collect();
        assert!(left.is_empty(), "left in TMPDIR: {left:?}");
    }
}

impl Work {
    /// `sh -c SCRIPT` in the working directory, in a private mount namespace whose /dev/shm is a
    /// fresh tmpfs of `shm_size` (`1m`): a test fills or lists it, never the machine's own. `$H`
    /// is the harness. None (the test is skipped, with a line saying so) without `unshare -m`
    /// (not root); the script's exit status 99 means the tmpfs could not be mounted.
    pub fn private_shm(&self, shm_size: &str, script: &str) -> Option<Output> {
        let can = Command::new("unshare").args(["-m", "true"]).output();
        if !can.is_ok_and(|o| o.status.success()) {
            eprintln!("skipped: needs `unshare -m` (root) for a private /dev/shm");
            return None;
        }
        let script = format!("mount -t tmpfs -o size={shm_size} tmpfs /dev/shm || exit 99\n{script}");
        let o = Command::new("unshare")
            .args(["-m", "--propagation", "private", "sh", "-c", &script])
            .current_dir(&self.dir)
            .env("TMPDIR", &self.tmpdir)
            .env("H", env!("CARGO_BIN_EXE_harness"))
            .env_remove("HARNESS_COMEDI_LIB")
            .output()
            .unwrap();
        assert_ne!(o.status.code(), Some(99), "mounting a tmpfs on /dev/shm: {}", String::from_utf8_lossy(&o.stderr));
        Some(o)
    }
}

/// Every path under `dir`, relative to it, sorted.
pub fn list(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            out.push(p.strip_prefix(base).unwrap().display().to_string());
            if p.is_dir() {
                walk(base, &p, out);
            }
        }
    }
    walk(dir, dir, &mut out);
    out.sort();
    out
}
