//! How the sim and the robot processes reach each other: the iceoryx2
//! [`services`] and their limits, the one-wake-up-per-tick [`doorbell`],
//! the deadline [`wait`], the command tags ([`auth`]) and the run's
//! shared-memory [`files`]; [`zenoh_link`] for robot processes on other
//! hosts.

pub mod auth;
pub mod doorbell;
pub mod files;
pub mod keyfile;
pub mod services;
pub mod wait;
pub mod zenoh_link;

pub use doorbell::Doorbell;
pub use files::{remove_dead_nodes, remove_run_files, remove_stale_runs, run_files, FILE_DIRS};
pub use services::*;
pub use wait::{monotonic_ns, wait_until, FileDescriptorSet, Stopwatch};
