//! gyroswarm's robot controller: everything around the pure law
//! ([`gyroswarm_law`], the crate in `robot-process/law/`), from a state
//! sample in shared memory to the signed command sample sent back.
//!
//! | module | what it is |
//! |---|---|
//! | [`controller`] | the robots of one process: their neighbourhoods and observations ([`controller::local`]), fault injection, sample checks and delay compensation ([`controller::group`], [`controller::faults`]), and the wire codec ([`controller::codec`]) — shared with the sim's in-process run, so both compute the same bits |
//! | [`transport`] | the iceoryx2 services and their limits, the deadline wait, the command tags ([`transport::auth`]), the run's shared-memory files, Zenoh's keys and sample bytes ([`transport::zenoh_link`]) and remote processes' key files ([`transport::keyfile`]) |
//! | [`serving`] | what a robot process is and does with one state sample, whatever carries it: configuration, end, the robots' side of a state |
//! | [`process`] | the robot-controller process over shared memory: its loop and its `main` |
//! | [`remote`] | the same loop over Zenoh, and the `main` of a process on another host |
//! | [`alloc_count`] | a counting global allocator, for the tests that prove the loop allocates nothing |

pub mod alloc_count;
pub mod controller;
pub mod process;
pub mod remote;
pub mod serving;
pub mod transport;
