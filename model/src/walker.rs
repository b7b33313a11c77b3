//! walker: being written.
