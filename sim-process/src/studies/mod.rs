//! Many seeded runs and what they add up to: Monte-Carlo studies and
//! parameter sweeps ([`montecarlo`]: Table 1), and the fault sweep
//! ([`fault_sweep`]: how the law copes with dropped and delayed samples).

pub mod fault_sweep;
pub mod montecarlo;
