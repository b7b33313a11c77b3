//! The store's behaviour, one suite run against both backends: SQLite in a temporary
//! directory, PostgreSQL when `SWARMGEAR_TEST_POSTGRES` holds a server URL (each test in a fresh
//! database it drops after). Without that variable the PostgreSQL tests say they skip, and fail
//! under `CI`.

mod support;

mod faults;
mod studies;
mod trials;
