//! The SwarmGear gRPC server: the `swarmgear.v1.TuningService` handlers and the infrastructure
//! around them (cost model and limits, admission, job control, auth, transport, per-call logging and
//! deadlines).
//!
//! A request flows `call` (request id, deadline, panic guard) → `auth` (bearer token) →
//! `service` (predict the cost, convert, admit by cost, run cancellably, convert back).

pub mod app;
pub mod auth;
pub mod call;
pub mod cluster;
pub mod connections;
pub mod cost;
pub mod dashboard;
pub mod jobs;
pub mod limits;
pub mod service;
pub mod status;
pub mod studies;
