//! The files a run leaves in shared memory, and removing them: after a
//! run, and after earlier runs whose processes died.

use super::services::{config, Ipc};
use iceoryx2::prelude::*;

/// Removes what dead nodes of this run's prefix left behind (a SIGKILLed
/// process cannot clean up after itself). Returns how many were removed.
pub fn remove_dead_nodes(config: &Config) -> usize {
    let mut removed = 0;
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::<Ipc>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

/// Where iceoryx2 keeps its files (its defaults).
pub const FILE_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// Every file under [`FILE_DIRS`] whose name starts with `prefix`.
pub fn run_files(prefix: &str) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack: Vec<std::path::PathBuf> = FILE_DIRS.iter().map(std::path::PathBuf::from).collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            match e.file_type() {
                Ok(t) if t.is_dir() => stack.push(path),
                Ok(_) if e.file_name().to_string_lossy().starts_with(prefix) => out.push(path),
                _ => {}
            }
        }
    }
    out
}

/// Removes the files of a run whose processes are all gone (iceoryx2 keeps
/// a global management segment per prefix; a prefix is one run's).
pub fn remove_run_files(prefix: &str) {
    for f in run_files(prefix) {
        let _ = std::fs::remove_file(f);
    }
}

/// Cleans up after earlier gyroswarm runs whose sim died (SIGKILL, crash):
/// their dead nodes' resources, then their remaining files. A run's prefix
/// is `gyroswarm_<sim pid>_<n>_`; a run whose sim pid is alive is left alone.
pub fn remove_stale_runs() {
    let mut prefixes: Vec<(String, u32)> = Vec::new();
    for f in run_files("gyroswarm_") {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut parts = name.splitn(4, '_');
        let (Some(_), Some(pid), Some(n)) = (parts.next(), parts.next(), parts.next()) else {
            continue;
        };
        let (Ok(pid_num), true) = (pid.parse::<u32>(), n.chars().all(|c| c.is_ascii_digit())) else {
            continue;
        };
        let prefix = format!("gyroswarm_{pid}_{n}_");
        if !prefixes.iter().any(|p| p.0 == prefix) {
            prefixes.push((prefix, pid_num));
        }
    }
    for (prefix, pid) in prefixes {
        if std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        if let Ok(c) = config(&prefix) {
            remove_dead_nodes(&c);
        }
        remove_run_files(&prefix);
    }
}
