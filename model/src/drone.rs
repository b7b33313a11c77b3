//! drone: being written.
