//! topology: being written.
