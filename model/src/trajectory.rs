//! trajectory: being written.
