//! Unit tests of formation tuning.
