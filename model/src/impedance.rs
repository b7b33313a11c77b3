//! impedance: being written.
