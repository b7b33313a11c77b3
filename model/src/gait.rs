//! gait: being written.
