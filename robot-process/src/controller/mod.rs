//! The controller around the law, the same in a robot process and in the
//! sim's in-process run: [`local`] builds each robot's observation from its
//! neighbourhood and applies the law, [`group`] serves the robots of one
//! process tick by tick (fault injection, stale and out-of-order samples,
//! delay compensation), [`faults`] is the robot side of fault injection and
//! [`codec`] turns commands into the samples that cross shared memory.

pub mod codec;
pub mod faults;
pub mod group;
pub mod local;
