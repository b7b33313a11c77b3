//! servo: being written.
