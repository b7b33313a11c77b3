//! leg: being written.
