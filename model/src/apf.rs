//! apf: being written.
