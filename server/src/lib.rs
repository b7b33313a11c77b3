//! The SwarmGear gRPC server: the `swarmgear.v1.TuningService` handlers and the infrastructure
//! around them (limits, validation, job control, auth, per-call logging and deadlines).
//!
//! A request flows `call` (request id, deadline, panic guard) → `auth` (bearer token) →
//! `service` (validate, take a job slot, convert, run on the blocking pool, convert back).

pub mod app;
pub mod auth;
pub mod call;
pub mod connections;
pub mod convert;
pub mod jobs;
pub mod limits;
pub mod service;
pub mod validate;
