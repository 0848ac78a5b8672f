//! Small file helpers shared by the commands.
use anyhow::{Context, Result};
use std::path::Path;

/// Write `bytes` to `path` through a temporary file in the same directory and a rename: a failed run
/// never leaves a half-written file behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).with_context(|| format!("cannot write in {}", dir.display()))?;
    std::io::Write::write_all(&mut tmp, bytes)?;
    persist(tmp, path)
}

/// Rename a complete temporary file onto `dest` (readable by everyone: tempfile creates 0600),
/// refusing a `dest` that is no regular file ([`refuse_special_output`]).
pub fn persist(tmp: tempfile::NamedTempFile, dest: &Path) -> Result<()> {
    tmp.as_file().set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))?;
    refuse_special_output(dest)?;
    tmp.persist(dest).with_context(|| format!("cannot write {}", dest.display()))?;
    Ok(())
}

/// Rename a complete file `tmp` onto `dest` ([`persist`] for a file that is no `NamedTempFile`).
pub fn rename_into_place(tmp: &Path, dest: &Path) -> Result<()> {
    refuse_special_output(dest)?;
    std::fs::rename(tmp, dest).with_context(|| format!("cannot write {}", dest.display()))
}

/// Outputs are only ever regular files or directories. A rename onto a character device or a FIFO
/// would replace it with a regular file (as root, `--out /dev/null` would replace /dev/null), so
/// an existing output of another kind is refused, by name. Checked when a command starts (from
/// [`refuse_input_as_output`] and [`ResultDir::create`]) and again at the rename.
pub fn refuse_special_output(path: &Path) -> Result<()> {
    use std::os::unix::fs::FileTypeExt;
    let Ok(m) = std::fs::metadata(path) else { return Ok(()) };
    let t = m.file_type();
    let kind = if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else {
        return Ok(());
    };
    anyhow::bail!(
        "{} is {kind}, not a regular file or directory: outputs are only written as regular files \
         (replacing it would destroy it); choose another output",
        path.display()
    )
}

/// Largest text input (a scenario, a PARAMS.toml) the harness reads: 16 MiB, thousands of times
/// what any of them holds.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// Read a UTF-8 text input (`what` names it in messages) of at most `max` bytes. Bounded for devices
/// and pipes too (`/dev/zero` is an error, not a process that grows until it is killed).
pub fn read_text(path: &Path, what: &str, max: u64) -> Result<String> {
    let f = std::fs::File::open(path).with_context(|| format!("cannot read {what} {}", path.display()))?;
    if f.metadata().is_ok_and(|m| m.is_dir()) {
        anyhow::bail!("cannot read {what} {}: it is a directory", path.display());
    }
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut std::io::Read::take(f, max + 1), &mut bytes)
        .with_context(|| format!("cannot read {what} {}", path.display()))?;
    if bytes.len() as u64 > max {
        anyhow::bail!(
            "{what} {} is larger than {}, the most this command reads: is it the right file?",
            path.display(),
            human_bytes(max)
        );
    }
    String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "{what} {} is not UTF-8 text (invalid byte at offset {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })
}

/// An error and its sources as one line, each text once (a message that already quotes its
/// source is not followed by it again).
pub fn error_text(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = String::new();
    let mut cur = Some(e);
    while let Some(c) = cur {
        let s = c.to_string();
        if !s.is_empty() && !out.contains(&s) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&s);
        }
        cur = c.source();
    }
    out
}

/// Where the result of a run that stopped early (interrupted, a fault) goes: `dest` when nothing
/// is there, else beside it as `<stem>.partial.<ext>` (`<name>.partial` for a directory), so that
/// an earlier result under the final name survives.
pub fn partial_path(dest: &Path) -> std::path::PathBuf {
    if std::fs::symlink_metadata(dest).is_err() {
        return dest.to_path_buf();
    }
    let stem = dest.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "result".into());
    let name = match dest.extension() {
        Some(ext) if !dest.is_dir() => format!("{stem}.partial.{}", ext.to_string_lossy()),
        _ => format!("{}.partial", dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or(stem)),
    };
    dest.with_file_name(name)
}

/// Remove the entries of `dir` that belong to a process that is gone: `owner` gives the pid a
/// name carries (None for a name that is not ours). They are what a run killed by SIGKILL, or one
/// that crashed, could not remove: FMU unpack directories, mailboxes, partial results. Best
/// effort: errors are ignored. Entries of this process and of live ones are kept.
pub fn sweep_dead(dir: &Path, owner: impl Fn(&str) -> Option<i32>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let me = std::process::id() as i32;
    for e in entries.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(&owner) else { continue };
        if pid == me || !process_gone(pid) {
            continue;
        }
        let _ = if e.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_dir_all(e.path())
        } else {
            std::fs::remove_file(e.path())
        };
    }
}

/// The pid of a name `<prefix><pid>...` (digits up to the first non-digit), if it has one.
pub fn pid_after(name: &str, prefix: &str) -> Option<i32> {
    let rest = name.strip_prefix(prefix)?;
    let end = rest.find(|c: char| !c.is_ascii_digit()).unwrap_or(rest.len());
    rest[..end].parse().ok().filter(|&p| p > 0)
}

/// Sweep from `dir` the hidden `.<name>.partial-<pid>-<n>` and `.<name>.old-<pid>-<n>` entries
/// of runs that are gone ([`ResultDir`]'s directories, streamed traces).
pub fn sweep_dead_partials(dir: &Path) {
    sweep_dead(dir, |name| {
        let hidden = name.strip_prefix('.')?;
        let (_, tail) = hidden.rsplit_once(".partial-").or_else(|| hidden.rsplit_once(".old-"))?;
        let (pid, n) = tail.split_once('-')?;
        if n.is_empty() || !n.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        pid_after(pid, "").filter(|p| p.to_string() == pid)
    });
}

/// This process's command line as a shell would take it back (for manifests): each argument
/// single-quoted unless it is plain, so `--out "my dir"` is not two arguments.
pub fn command_line() -> String {
    let quote = |a: std::ffi::OsString| {
        let a = a.to_string_lossy().into_owned();
        let plain = |c: char| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c);
        if !a.is_empty() && a.chars().all(plain) {
            a
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    std::env::args_os().map(quote).collect::<Vec<_>>().join(" ")
}

/// The workspace root (where `cargo run -p harness` was built from).
pub fn workspace_root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// An advisory lock on an output for the whole command, so that a second harness process writing
/// the same output fails at once, naming the first, instead of both reporting success with one
/// result lost. It is flock(2) on a hidden `.<name>.lock` beside the output, which holds the pid
/// and is removed on release.
pub struct OutputLock {
    path: std::path::PathBuf,
    _file: std::fs::File,
}

impl OutputLock {
    pub fn acquire(dest: &Path) -> Result<OutputLock> {
        use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
        let parent = dest.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "result".into());
        let path = parent.join(format!(".{name}.lock"));
        loop {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o644)
                .open(&path)
                .with_context(|| format!("cannot create the lock {}", path.display()))?;
            match rustix::fs::flock(&file, rustix::fs::FlockOperation::NonBlockingLockExclusive) {
                Ok(()) => {}
                Err(rustix::io::Errno::WOULDBLOCK) => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    let pid = holder.trim();
                    let by = if pid.is_empty() { String::new() } else { format!(" (pid {pid})") };
                    anyhow::bail!(
                        "{} is being written by another harness process{by}: wait for it to finish, or choose \
                         another output",
                        dest.display()
                    );
                }
                Err(e) => anyhow::bail!("cannot lock {}: {e}", path.display()),
            }
            // The previous holder removes the file on release: a lock on a file no longer at `path`
            // guards nothing, so take the one that is there now.
            let here = std::fs::metadata(&path).ok().map(|m| (m.dev(), m.ino()));
            let mine = file.metadata().ok().map(|m| (m.dev(), m.ino()));
            if here.is_none() || here != mine {
                continue;
            }
            file.set_len(0)?;
            std::io::Write::write_all(&mut &file, format!("{}\n", std::process::id()).as_bytes())?;
            return Ok(OutputLock { path, _file: file });
        }
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked (the file closes after this), so no one locks a stale file.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A result directory (`run --out`, `paper --out`, ...) built aside and swapped in, so that old
/// and new files never mix and an interrupted or failed command leaves the previous result whole.
///
/// Files are written into `<parent>/.<name>.partial-<pid>-<n>/`; [`ResultDir::commit`] writes a
/// `manifest.json` listing them, moves an existing result aside, renames the new one into place
/// and removes the old one. An existing directory that is not a harness result (it has files but
/// no manifest) is refused: it may hold the user's own files, inputs included. Dropped without
/// commit (an error), the partial directory is removed.
pub struct ResultDir {
    dest: std::path::PathBuf,
    tmp: std::path::PathBuf,
    committed: bool,
    _lock: OutputLock,
}

/// Name of the manifest in every result directory.
pub const MANIFEST: &str = "manifest.json";

impl ResultDir {
    /// Start a result directory for `dest` (checked now, so a long run is not wasted).
    pub fn create(dest: &Path) -> Result<ResultDir> {
        Self::check_replaceable(dest)?;
        let parent = dest.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
        let lock = OutputLock::acquire(dest)?;
        sweep_dead_partials(parent);
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "result".into());
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(0);
        let tmp = parent.join(format!(".{name}.partial-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
        std::fs::create_dir(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        Ok(ResultDir { dest: dest.to_path_buf(), tmp, committed: false, _lock: lock })
    }

    fn check_replaceable(dest: &Path) -> Result<()> {
        refuse_special_output(dest)?;
        if !dest.exists() {
            return Ok(());
        }
        if !dest.is_dir() {
            anyhow::bail!("{} exists and is not a directory: choose another output directory", dest.display());
        }
        let mut entries = std::fs::read_dir(dest).with_context(|| format!("cannot read {}", dest.display()))?;
        if entries.next().is_none() || dest.join(MANIFEST).is_file() {
            return Ok(());
        }
        anyhow::bail!(
            "{} exists and is not a harness result directory (no {MANIFEST}): it may hold your own files, \
             which this command would replace; choose another output directory or empty it",
            dest.display()
        )
    }

    /// Where to write the files (the partial directory).
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// A file of the result (in the partial directory).
    pub fn file(&self, rel: &str) -> std::path::PathBuf {
        self.tmp.join(rel)
    }

    /// The destination.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// [`ResultDir::commit`] for a run that stopped early: into the destination when nothing is
    /// there, else beside it ([`partial_path`]), so an earlier result survives. Returns where.
    pub fn commit_partial(mut self, extra: serde_json::Value) -> Result<std::path::PathBuf> {
        self.dest = partial_path(&self.dest);
        let dest = self.dest.clone();
        self.commit(extra)?;
        Ok(dest)
    }

    /// Write the manifest (`extra` is merged in: the command, how the run ended) and swap the
    /// directory into place. Returns the files, relative to the result directory.
    pub fn commit(mut self, extra: serde_json::Value) -> Result<Vec<String>> {
        let mut files = Vec::new();
        collect_files(&self.tmp, Path::new(""), &mut files)?;
        files.sort();
        let mut m = serde_json::json!({ "written_by": "harness", "files": files });
        if let (Some(o), serde_json::Value::Object(e)) = (m.as_object_mut(), extra) {
            o.extend(e);
        }
        write_atomic(&self.tmp.join(MANIFEST), serde_json::to_string_pretty(&m)?.as_bytes())?;
        Self::check_replaceable(&self.dest)?;
        let old = self.tmp.with_file_name(
            self.tmp.file_name().map(|n| n.to_string_lossy().replace(".partial-", ".old-")).unwrap_or_default(),
        );
        let had_old = self.dest.exists();
        if had_old {
            std::fs::rename(&self.dest, &old)
                .with_context(|| format!("cannot move the previous {} aside", self.dest.display()))?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.dest) {
            if had_old {
                let _ = std::fs::rename(&old, &self.dest);
            }
            return Err(anyhow::anyhow!("cannot move the new result into {}: {e}", self.dest.display()));
        }
        self.committed = true;
        if had_old {
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(files)
    }
}

impl Drop for ResultDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

fn collect_files(dir: &Path, rel: &Path, out: &mut Vec<String>) -> Result<()> {
    for e in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let e = e?;
        let r = rel.join(e.file_name());
        if e.file_type()?.is_dir() {
            collect_files(&e.path(), &r, out)?;
        } else {
            out.push(r.to_string_lossy().into_owned());
        }
    }
    Ok(())
}

/// Whether two paths name the same file (by canonical path; a path that does not exist yet by
/// its directory's canonical path and its name).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (canonical_or_planned(a), canonical_or_planned(b)) {
        (Some(x), Some(y)) => x == y,
        _ => false,
    }
}

fn canonical_or_planned(p: &Path) -> Option<std::path::PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Some(c);
    }
    let parent = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    Some(parent.canonicalize().ok()?.join(p.file_name()?))
}

/// Refuse to write `output` when it is one of the command's `inputs` (by canonical path), or
/// when it is no regular file or directory ([`refuse_special_output`]).
pub fn refuse_input_as_output(output: &Path, inputs: &[&Path]) -> Result<()> {
    refuse_special_output(output)?;
    let Some(out) = canonical_or_planned(output) else { return Ok(()) };
    for i in inputs {
        if let Some(ci) = canonical_or_planned(i) {
            if ci == out || ci.starts_with(&out) && out.is_dir() {
                anyhow::bail!(
                    "{} is an input of this command ({}); writing the output there would destroy it: choose another output",
                    output.display(),
                    i.display()
                );
            }
        }
    }
    Ok(())
}

/// Replace several files as one result: every file is written beside its destination first, then
/// all are renamed into place; if a rename fails, the ones already replaced get their earlier
/// content back and the new files are removed, so a result of several files is never half new.
/// A destination that exists and is not a regular file (a directory, a device) is refused first.
pub fn write_atomic_all(files: &[(&Path, &[u8])]) -> Result<()> {
    for (p, _) in files {
        if let Ok(m) = std::fs::symlink_metadata(p) {
            if !m.file_type().is_file() {
                anyhow::bail!("cannot write {}: it exists and is not a regular file", p.display());
            }
        }
    }
    let mut staged = Vec::with_capacity(files.len());
    for (p, bytes) in files {
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mut tmp = tempfile::NamedTempFile::new_in(dir).with_context(|| format!("cannot write {}", p.display()))?;
        std::io::Write::write_all(&mut tmp, bytes).with_context(|| format!("cannot write {}", p.display()))?;
        tmp.as_file().sync_all().with_context(|| format!("cannot write {}", p.display()))?;
        tmp.as_file().set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))?;
        // The earlier content, to put back if a later file cannot be replaced.
        let old = std::fs::read(p).ok();
        staged.push((*p, tmp, old));
    }
    let mut done: Vec<(&Path, Option<Vec<u8>>)> = Vec::new();
    for (p, tmp, old) in staged {
        if let Err(e) = tmp.persist(p) {
            for (q, prev) in done {
                let _ = match prev {
                    Some(b) => std::fs::write(q, b),
                    None => std::fs::remove_file(q),
                };
            }
            return Err(anyhow::anyhow!("cannot write {}: {}", p.display(), e.error))
                .context("nothing was replaced: the earlier result is as it was");
        }
        done.push((p, old));
    }
    Ok(())
}

/// SHA-256 of a file's content, in hex (a study's inputs are identified by content, not by path).
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest;
    let mut f = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = std::io::Read::read(&mut f, &mut buf).with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// A time for messages: to the nanosecond, without trailing zeros (0.3001, not
/// 0.30010000000000003).
pub fn fmt_time(t: f64) -> String {
    if !t.is_finite() {
        return t.to_string();
    }
    let s = format!("{t:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// A byte count for messages (kB, MB, GB).
pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.1} MB", b / 1e6)
    } else {
        format!("{:.0} kB", (b / 1e3).max(1.0))
    }
}

/// Whether no process `pid` exists (kill(pid, 0) fails with ESRCH; a process of another user
/// exists). Also what tells a stale DAQ mailbox of a killed emulator.
pub fn process_gone(pid: i32) -> bool {
    if pid <= 0 {
        return true;
    }
    // SAFETY: kill with signal 0 sends nothing; it only checks whether the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH)
}

/// The FMUs of this workspace: (modelIdentifier, cargo package, carries the Duhem parameters).
pub const FMUS: [(&str, &str, bool); 3] = [
    ("PiezoStage", "fmu-plant", true),
    ("StageController", "fmu-controller", true),
    ("TrajectoryGenerator", "fmu-trajectory", false),
];

pub fn target_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"))
}

/// Where `harness package` puts the FMUs by default.
pub fn default_fmu_dir() -> std::path::PathBuf {
    target_dir().join("fmu")
}

/// A command that ran and stopped early (interrupted, a fault): what was kept, and the exit
/// status (130 for SIGINT, 143 for SIGTERM, 1 for a fault). `main` prints the one line and exits
/// with the code, after everything was dropped (unpack directories removed).
#[derive(Debug)]
pub struct Stopped {
    pub code: i32,
    pub message: String,
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Stopped {}

/// Most worker threads `--jobs` may ask for: 4 per core (more only adds overhead).
pub fn max_jobs() -> usize {
    4 * std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// `--jobs` as every parallel command takes it: 0 is an error, more than [`max_jobs`] is capped
/// with a one-line warning.
pub fn cap_jobs(jobs: Option<usize>) -> anyhow::Result<Option<usize>> {
    match jobs {
        Some(0) => anyhow::bail!("--jobs must be at least 1"),
        Some(j) if j > max_jobs() => {
            let cap = max_jobs();
            eprintln!("warning: --jobs {j} is more than 4 per core: using {cap}");
            Ok(Some(cap))
        }
        j => Ok(j),
    }
}

/// Today's date in UTC, `YYYY-MM-DD` (civil from days since 1970, Hinnant's algorithm).
pub fn utc_date() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    civil_date((secs / 86_400) as i64)
}

fn civil_date(days: i64) -> String {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_of_known_days() {
        assert_eq!(super::civil_date(0), "1970-01-01");
        assert_eq!(super::civil_date(11_016), "2000-02-29");
        assert_eq!(super::civil_date(20_453), "2025-12-31");
        assert_eq!(super::civil_date(-1), "1969-12-31");
    }

    #[test]
    fn the_atomic_writer_refuses_a_fifo_and_leaves_it() {
        use std::os::unix::fs::FileTypeExt;
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("pipe");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        let e = format!("{:#}", write_atomic(&fifo, b"x").unwrap_err());
        assert!(e.contains("is a FIFO (named pipe), not a regular file or directory"), "{e}");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(names, ["pipe"], "no temporary file left");
    }

    #[test]
    fn partial_results_of_dead_processes_are_swept_and_others_kept() {
        let d = tempfile::tempdir().unwrap();
        // pid 1 (init) is alive; a pid above the kernel's pid_max is not.
        let dead = 1 << 22 | 12345;
        let keep = [".o.partial-1-0".to_string(), ".o.partial-x-0".into(), "o.partial-99999999-0".into()];
        let gone = [format!(".o.partial-{dead}-0"), format!(".r.csv.partial-{dead}-3"), format!(".o.old-{dead}-1")];
        for n in keep.iter().chain(&gone) {
            std::fs::create_dir(d.path().join(n)).unwrap();
        }
        sweep_dead_partials(d.path());
        let mut left: Vec<String> =
            std::fs::read_dir(d.path()).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into()).collect();
        left.sort();
        let mut want = keep.to_vec();
        want.sort();
        assert_eq!(left, want);
    }
}
