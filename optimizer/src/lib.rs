//! Tuning over the SwarmGear simulators: formation and gait problems solved by simulation in the
//! loop (argmin), constrained placement (clarabel), parallel sweeps (rayon), and the schedules a
//! hardware client executes, verified before they are returned.

pub mod calibration;
pub mod error;
pub mod formation;
pub mod gait_tuning;
pub mod mission;
pub mod placement;
pub mod run_control;
pub mod schedule;
pub mod sweep;
