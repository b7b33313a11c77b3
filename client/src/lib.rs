//! The swarmgear client library: the CLI's building blocks (the CLI in `main.rs` adds its own
//! modules), starting with calibration of the simulators from logs.

pub mod calibrate;
