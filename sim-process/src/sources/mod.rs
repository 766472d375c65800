//! Where a tick's commands come from ([`crate::engine::CommandSource`]):
//! the law in the sim's own process ([`inproc`]), or robot processes over
//! iceoryx2 shared memory ([`ipc`]: the launcher, the deadline-bounded
//! collection of commands, the pacer).

pub mod inproc;
pub mod ipc;

pub use inproc::{group_config, InProc};
