//! The swarmgear client library: the `swarmgear` CLI (scenario files, in-process or remote runs,
//! outputs, plots, the paper reproduction and the benchmarks).

pub mod cli;
pub mod output;
pub mod plot;
pub mod scenario;
