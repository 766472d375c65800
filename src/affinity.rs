//! Which CPUs this process may run on, and pinning a thread to some of
//! them: the latency harness's probe and the runtime bench's cross-CPU
//! case.

/// The CPUs the calling thread may run on (its affinity mask; all of
/// `available_parallelism` when the mask cannot be read).
pub fn cpus() -> Vec<usize> {
    match rustix::thread::sched_getaffinity(None) {
        Ok(set) => (0..rustix::thread::CpuSet::MAX_CPU)
            .filter(|&c| set.is_set(c))
            .collect(),
        Err(_) => (0..std::thread::available_parallelism().map_or(1, |n| n.get())).collect(),
    }
}

/// Lets the calling thread run on `cpus` only; whether it could.
pub fn pin(cpus: &[usize]) -> bool {
    let mut set = rustix::thread::CpuSet::new();
    for &c in cpus {
        set.set(c);
    }
    rustix::thread::sched_setaffinity(None, &set).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thread pinned to one of its CPUs may run on that one only, and
    /// pinned to all of them again has them all back.
    #[test]
    fn a_thread_pinned_has_the_cpus_it_was_given() {
        let mine = cpus();
        assert!(!mine.is_empty());
        let last = mine[mine.len() - 1];
        assert!(pin(&[last]));
        assert_eq!(cpus(), vec![last]);
        assert!(pin(&mine));
        assert_eq!(cpus(), mine);
        assert!(!pin(&[]), "an empty set is refused");
    }
}
