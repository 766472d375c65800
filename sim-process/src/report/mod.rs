//! Figures: the paper's Figures 1–5, sweep and fault-sweep plots, latency
//! percentile plots ([`plots`]).

pub mod plots;
