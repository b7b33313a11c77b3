//! The swarmgear client library: the `swarmgear` CLI (scenario files, in-process runs, outputs,
//! plots, the paper reproduction and the benchmarks), calibration of the simulators from logs, and the hardware client that executes
//! verified schedules on Dynamixel servos and MAVLink drones.

pub mod calibrate;
pub mod cli;
pub mod hardware;
pub mod memory;
pub mod output;
pub mod plot;
pub mod scenario;
