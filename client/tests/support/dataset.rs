//! The SwarmTouch flights the build script found (`client/build.rs` sets `cfg(swarmtouch_data)`
//! and `SWARMTOUCH_DATA`), for the data-set tests, which are ignored, with the reason in the test
//! summary, when it did not (included with `#[path]` by `calibrate_dataset.rs` and
//! `calibrate_cascade.rs`).

use std::path::PathBuf;

/// The data set's directory.
#[cfg(swarmtouch_data)]
pub fn dataset() -> PathBuf {
    PathBuf::from(env!("SWARMTOUCH_DATA"))
}

/// Never reached: the tests that call it are ignored without the data.
#[cfg(not(swarmtouch_data))]
pub fn dataset() -> PathBuf {
    panic!("the SwarmTouch data set is not here (client/build.rs looked for it); set SWARMGEAR_SHARED")
}
