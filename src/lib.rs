//! Workspace root of gyroswarm: see README.md. The crates are `shared-types`, `robot-process` and `sim-process`.

pub mod affinity;
pub mod netns;
