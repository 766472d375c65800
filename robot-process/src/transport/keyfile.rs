//! Key files for robot processes on other hosts (docs/zenoh.md): with no
//! stdin pipe across hosts, `sim-process keys` writes one file per remote
//! process beforehand, mode 0600 in a 0700 folder; the user copies each to
//! its host (as an SSH key is), `sim-process run --remote-keys DIR` reads
//! them all, and `robot-process --key-file FILE` its own. A file names the
//! run (the Zenoh key space both sides use), the robots the process serves
//! and its key.

use super::auth::Key;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// What a key file holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyFile {
    /// The run's name: its Zenoh key space.
    pub run: String,
    /// First robot served.
    pub first: u32,
    /// Robots served.
    pub count: u32,
    /// The process's command key, 64 hex digits.
    pub key: String,
}

/// A key file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// The file system refused.
    #[error("{path}: {err}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What failed.
        err: std::io::Error,
    },
    /// Not a key file.
    #[error("{path}: not a key file: {msg}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Why.
        msg: String,
    },
    /// Readable by others.
    #[error("{path}: mode {mode:o} lets others read the key; chmod 600 it")]
    Exposed {
        /// The file.
        path: PathBuf,
        /// Its mode bits.
        mode: u32,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeyFileError + '_ {
    move |err| KeyFileError::Io {
        path: path.to_path_buf(),
        err,
    }
}

/// The file name of the process serving `first .. first + count`.
pub fn file_name(first: u32, count: u32) -> String {
    format!("robots-{first}-{}.key", first + count - 1)
}

impl KeyFile {
    /// The key.
    pub fn key(&self, path: &Path) -> Result<Key, KeyFileError> {
        Key::from_hex(&self.key).map_err(|e| KeyFileError::Malformed {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })
    }

    /// Reads `path`, refusing a file others can read.
    pub fn read(path: &Path) -> Result<(KeyFile, Key), KeyFileError> {
        let meta = std::fs::metadata(path).map_err(io(path))?;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(KeyFileError::Exposed {
                path: path.to_path_buf(),
                mode,
            });
        }
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let f: KeyFile = serde_json::from_str(&text).map_err(|e| KeyFileError::Malformed {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        let bad = |msg: &str| KeyFileError::Malformed {
            path: path.to_path_buf(),
            msg: msg.into(),
        };
        if f.count == 0 || f.first.checked_add(f.count).is_none() {
            return Err(bad("count is 0, or first + count overflows"));
        }
        // the run name becomes a level of the Zenoh keys: no wildcards, no '/'
        if f.run.is_empty() || !f.run.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            return Err(bad("run must be letters, digits and '_'"));
        }
        let key = f.key(path)?;
        Ok((f, key))
    }

    /// Writes it to `path` (mode 0600; an existing file is not replaced).
    pub fn write(&self, path: &Path) -> Result<(), KeyFileError> {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .map_err(io(path))?;
        let text = serde_json::to_string_pretty(self).map_err(|e| KeyFileError::Malformed {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        writeln!(file, "{text}").map_err(io(path))
    }
}

/// Creates folder `dir` (mode 0700; it must not exist yet) with one key
/// file per process of `robots` robots in processes of `group`, fresh keys
/// and the run name `run`; only the processes whose first robot passes
/// `remote` get one. Returns the files written.
pub fn write_all(
    dir: &Path,
    run: &str,
    robots: usize,
    group: usize,
    remote: impl Fn(u32) -> bool,
) -> Result<Vec<PathBuf>, KeyFileError> {
    std::fs::DirBuilder::new().mode(0o700).create(dir).map_err(io(dir))?;
    let mut out = Vec::new();
    for p in 0..robots.div_ceil(group.max(1)) {
        let first = (p * group) as u32;
        let count = group.min(robots - p * group) as u32;
        if !remote(first) {
            continue;
        }
        let key = Key::random().map_err(|e| KeyFileError::Io {
            path: dir.to_path_buf(),
            err: std::io::Error::other(e.to_string()),
        })?;
        let f = KeyFile {
            run: run.to_string(),
            first,
            count,
            key: key.to_hex(),
        };
        let path = dir.join(file_name(first, count));
        f.write(&path)?;
        out.push(path);
    }
    Ok(out)
}

/// Every key file (`*.key`) in `dir`, by first robot.
pub fn read_all(dir: &Path) -> Result<Vec<(KeyFile, Key, PathBuf)>, KeyFileError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = e.map_err(io(dir))?.path();
        if path.extension().is_some_and(|x| x == "key") {
            let (f, k) = KeyFile::read(&path)?;
            out.push((f, k, path));
        }
    }
    out.sort_by_key(|(f, _, _)| f.first);
    Ok(out)
}

/// A fresh run name: `remote_` and 16 hex digits from the kernel's CSPRNG.
pub fn fresh_run_name() -> Result<String, KeyFileError> {
    let k = Key::random().map_err(|e| KeyFileError::Io {
        path: PathBuf::from("getrandom"),
        err: std::io::Error::other(e.to_string()),
    })?;
    Ok(format!("remote_{}", &k.to_hex()[..16]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_are_private_and_come_back() {
        let d = tempfile_dir();
        let dir = d.join("keys");
        let files = write_all(&dir, "remote_ab", 10, 4, |first| first != 4).unwrap();
        assert_eq!(
            files
                .iter()
                .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
                .collect::<Vec<_>>(),
            vec!["robots-0-3.key", "robots-8-9.key"]
        );
        assert_eq!(std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
        for f in &files {
            assert_eq!(std::fs::metadata(f).unwrap().permissions().mode() & 0o777, 0o600);
        }
        let all = read_all(&dir).unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(
            (all[1].0.first, all[1].0.count, all[1].0.run.as_str()),
            (8, 2, "remote_ab")
        );
        assert_ne!(all[0].1, all[1].1, "each process its own key");
        // a second write into the same folder refuses
        assert!(write_all(&dir, "remote_ab", 10, 4, |_| true).is_err());
        // a file others can read is refused, with the fix named
        std::fs::set_permissions(&files[0], std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = KeyFile::read(&files[0]).unwrap_err().to_string();
        assert!(e.contains("chmod 600"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    fn tempfile_dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("gyroswarm-keyfile-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
