//! Safe extraction of an FMU (or SSP) zip archive into a private temporary directory.
//!
//! Every entry is checked before anything is written: no absolute paths, no `..` components, no
//! symbolic links, no duplicate entries, and the bytes actually inflated (not the sizes the archive
//! claims) are bounded per entry and in total, so a decompression bomb stops at the limit.
use std::fs::{self, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Component, Path, PathBuf};

use super::FmuError;

/// Bounds on what an archive may unpack to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnpackLimits {
    /// Sum of the inflated sizes of all entries.
    pub max_total_bytes: u64,
    /// Inflated size of any one entry.
    pub max_entry_bytes: u64,
    /// Inflated size of `modelDescription.xml` (or `SystemStructure.ssd`).
    pub max_description_bytes: u64,
    /// Number of entries.
    pub max_entries: usize,
}

impl Default for UnpackLimits {
    fn default() -> Self {
        Self {
            max_total_bytes: 1 << 30,        // 1 GiB
            max_entry_bytes: 512 << 20,      // 512 MiB
            max_description_bytes: 64 << 20, // 64 MiB
            max_entries: 100_000,
        }
    }
}

const DIR_PREFIX: &str = "harness-fmu-";

pub use crate::util::process_gone;

/// Remove `harness-fmu-<pid>-*` directories under `parent` whose process no longer exists (left by a
/// run that crashed inside an FMU). Best effort: errors are ignored.
pub fn sweep_stale_dirs(parent: &Path) {
    crate::util::sweep_dead(parent, |name| crate::util::pid_after(name, DIR_PREFIX));
}

/// Unpack `archive_path` into a new private directory under `parent` (the system temp dir when
/// `None`). On any error the directory is removed before returning. `description` names the
/// entry that gets the tighter `max_description_bytes` bound.
pub fn unpack(
    archive_path: &Path,
    parent: Option<&Path>,
    limits: &UnpackLimits,
    description: &str,
) -> Result<tempfile::TempDir, FmuError> {
    let file = archive_path.to_path_buf();
    let err = |problem: String| FmuError::Archive { file: file.clone(), problem };

    let reader =
        fs::File::open(archive_path).map_err(|e| FmuError::Io { file: file.clone(), action: "open", source: e })?;
    let mut archive = zip::ZipArchive::new(io::BufReader::new(reader))
        .map_err(|e| err(format!("not a readable zip archive ({e})")))?;
    if archive.len() > limits.max_entries {
        return Err(err(format!("{} entries, more than the limit of {}", archive.len(), limits.max_entries)));
    }

    // The directory name carries our pid: a process killed inside an FMU (SIGSEGV, abort) cannot clean
    // up, so the next load removes directories whose process is gone.
    sweep_stale_dirs(parent.map(Path::to_path_buf).unwrap_or_else(std::env::temp_dir).as_path());
    let prefix = format!("{DIR_PREFIX}{}-", std::process::id());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix);
    let dir = match parent {
        Some(p) => builder.tempdir_in(p),
        None => builder.tempdir(),
    }
    .map_err(|e| FmuError::Io { file: file.clone(), action: "create a temporary directory for", source: e })?;

    // `dir` is dropped (and removed) on every early return below.
    let mut total: u64 = 0;
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).map_err(|e| err(format!("entry #{i} is unreadable ({e})")))?;
        let raw_name = String::from_utf8_lossy(entry.name_raw()).into_owned();
        let rel = safe_relative_path(&raw_name).map_err(|p| err(format!("entry '{raw_name}': {p}")))?;
        if entry.is_symlink() {
            return Err(err(format!("entry '{raw_name}' is a symbolic link")));
        }
        let Some(rel) = rel else { continue }; // the archive root itself
        let target = dir.path().join(&rel);
        if entry.is_dir() {
            fs::create_dir_all(&target)
                .map_err(|e| err(format!("entry '{raw_name}': cannot create directory ({e})")))?;
            continue;
        }
        if let Some(parent) = target.parent() {
            fs::create_dir_all(parent)
                .map_err(|e| err(format!("entry '{raw_name}': cannot create directory ({e})")))?;
        }
        let is_description = rel == Path::new(description);
        let entry_limit = if is_description {
            limits.max_description_bytes.min(limits.max_entry_bytes)
        } else {
            limits.max_entry_bytes
        };
        let limit = entry_limit.min(limits.max_total_bytes.saturating_sub(total));
        let mut out = OpenOptions::new().write(true).create_new(true).open(&target).map_err(|e| {
            if e.kind() == io::ErrorKind::AlreadyExists {
                err(format!("entry '{raw_name}' appears twice"))
            } else {
                err(format!("entry '{raw_name}': cannot write ({e})"))
            }
        })?;
        // Read one byte past the limit: reaching it proves the entry is too large, whatever
        // size its header claims.
        let written = copy_bounded(&mut entry, &mut out, limit.saturating_add(1))
            .map_err(|e| err(format!("entry '{raw_name}' is corrupt or truncated ({e})")))?;
        if written > limit {
            let what = if written > entry_limit || limit == entry_limit {
                format!("entry '{raw_name}' inflates to more than {entry_limit} bytes (decompression bomb?)")
            } else {
                format!("archive inflates to more than {} bytes in total (decompression bomb?)", limits.max_total_bytes)
            };
            return Err(err(what));
        }
        total += written;
    }
    Ok(dir)
}

fn copy_bounded(src: &mut impl Read, dst: &mut impl Write, max: u64) -> io::Result<u64> {
    let mut buf = [0u8; 64 * 1024];
    let mut n: u64 = 0;
    while n < max {
        let want = buf.len().min((max - n) as usize);
        let got = match src.read(&mut buf[..want]) {
            Ok(0) => break,
            Ok(k) => k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        dst.write_all(&buf[..got])?;
        n += got as u64;
    }
    Ok(n)
}

/// The entry name as a relative path inside the archive root, or why it is refused.
/// `Ok(None)` is the root itself (an entry named "./" for example).
pub(crate) fn safe_relative_path(name: &str) -> Result<Option<PathBuf>, &'static str> {
    if name.contains('\0') {
        return Err("name contains a NUL byte");
    }
    if name.starts_with('/') || name.starts_with('\\') {
        return Err("absolute path");
    }
    let bytes = name.as_bytes();
    if bytes.len() >= 2 && bytes[1] == b':' && bytes[0].is_ascii_alphabetic() {
        return Err("absolute path (drive letter)");
    }
    let mut out = PathBuf::new();
    // Archives written on Windows may use '\' as the separator: treat both alike.
    for part in name.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => return Err("path escapes the archive ('..' component)"),
            p => {
                // One component per part (defence in depth against platform path quirks).
                let mut comps = Path::new(p).components();
                match (comps.next(), comps.next()) {
                    (Some(Component::Normal(c)), None) => out.push(c),
                    _ => return Err("unsafe path component"),
                }
            }
        }
    }
    Ok(if out.as_os_str().is_empty() { None } else { Some(out) })
}

#[cfg(test)]
mod tests {
    use super::safe_relative_path;
    use std::path::PathBuf;

    #[test]
    fn entry_names() {
        assert_eq!(safe_relative_path("a/b.txt"), Ok(Some(PathBuf::from("a/b.txt"))));
        assert_eq!(safe_relative_path("./a//b"), Ok(Some(PathBuf::from("a/b"))));
        assert_eq!(safe_relative_path("a\\b"), Ok(Some(PathBuf::from("a/b"))));
        assert_eq!(safe_relative_path("./"), Ok(None));
        assert!(safe_relative_path("/etc/passwd").is_err());
        assert!(safe_relative_path("\\x").is_err());
        assert!(safe_relative_path("C:/x").is_err());
        assert!(safe_relative_path("a/../../x").is_err());
        assert!(safe_relative_path("..").is_err());
        assert!(safe_relative_path("a\\..\\x").is_err());
    }
}
