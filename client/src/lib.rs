//! The swarmgear client library: the hardware client that executes verified schedules on
//! Dynamixel servos and MAVLink drones (the CLI in `main.rs` adds its own modules).

pub mod hardware;
