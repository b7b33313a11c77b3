//! Emulated peers for testing and rehearsal without hardware: a Dynamixel Protocol 2.0 servo
//! bus on a serial port (a pseudo-terminal in tests) and a MAVLink autopilot on UDP. Both record
//! everything they receive and can inject faults.

pub mod autopilot;
pub mod servo_bus;

pub use autopilot::{AutopilotConfig, AutopilotEmulator, ReceivedFrame};
pub use servo_bus::{EmulatedServo, LoggedPacket, ServoEmulator, ServoFault};
