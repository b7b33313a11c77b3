//! Drives fuzz inputs through the real handlers in-process: decode as tonic would (refusing what
//! is over the message limit), call the `TuningService` method on a [`Tuner`] with a short
//! deadline, read a stream to its end, and classify what came back. A panic, an `INTERNAL`
//! status, a call that does not answer, or work that runs on long after its answer is a finding.
//!
//! The runtime must have exactly one blocking thread: then a no-op on the blocking pool completes
//! only after every job queued before it, which measures how long a call's work outlived its
//! answer (cancellation that is not honoured shows up there).

use std::time::Duration;

use prost::Message;
use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{
    CalibrateDronesRequest, PlanPlacementRequest, SimulateRequest, TuneFormationRequest, TuneGaitRequest,
    TuneMissionRequest,
};
use swarmgear_server::call::Deadline;
use swarmgear_server::jobs::JobLimiter;
use swarmgear_server::limits::Limits;
use swarmgear_server::service::Tuner;
use tokio_stream::StreamExt;
use tokio_util::sync::CancellationToken;
use tonic::{Code, Request, Status};

use crate::generate::{Input, Method};

/// What one input did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// prost refused the bytes (tonic answers that itself, before any handler).
    Undecodable,
    /// Over the message limit (tonic refuses it before decoding).
    Oversize,
    /// The handler answered with this code (`Ok` for a result).
    Answered(Code),
    /// A finding: the handler panicked, answered INTERNAL, did not answer in time, or its work
    /// ran on after the answer.
    Finding(Finding),
}

/// A bug the fuzzer found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finding {
    /// The handler's task panicked (the call layer would have turned it into INTERNAL).
    Panic(String),
    /// The handler answered INTERNAL (a panicking job, or an internal error).
    Internal(String),
    /// No answer within the deadline plus [`Driver::answer_slack`].
    Hang,
    /// The call answered, but its blocking work ran on for this long afterwards.
    Overrun(Duration),
}

impl Finding {
    /// A short name for file names and summaries.
    pub fn kind(&self) -> &'static str {
        match self {
            Finding::Panic(_) => "panic",
            Finding::Internal(_) => "internal",
            Finding::Hang => "hang",
            Finding::Overrun(_) => "overrun",
        }
    }
}

/// The service under test and the bounds of each call.
#[derive(Debug, Clone)]
pub struct Driver {
    tuner: Tuner,
    max_message_bytes: usize,
    /// The deadline each call carries.
    pub deadline: Duration,
    /// How much later than its deadline a call may answer, and how long its work may run on
    /// after the answer, before either is a finding.
    pub answer_slack: Duration,
}

/// The small limits the fuzzer runs with, so a valid input finishes in milliseconds.
pub fn fuzz_limits() -> Limits {
    Limits {
        max_message_bytes: 1 << 20,
        max_trajectory_samples: 20_000,
        max_followers: 10,
        max_concurrent_jobs: 2,
        max_evaluations: 40,
        ..Limits::default()
    }
}

impl Driver {
    /// A driver over a fresh service with `limits`, each call bounded by `deadline`.
    pub fn new(limits: Limits, deadline: Duration, answer_slack: Duration) -> Driver {
        let jobs = JobLimiter::from_limits(&limits, CancellationToken::new());
        Driver {
            tuner: Tuner::new(limits, jobs),
            max_message_bytes: limits.max_message_bytes,
            deadline,
            answer_slack,
        }
    }

    /// Runs one input to its end (answer, then the blocking pool drained).
    pub async fn run(&self, input: &Input) -> Outcome {
        if input.bytes.len() > self.max_message_bytes {
            return Outcome::Oversize;
        }
        let tuner = self.tuner.clone();
        let (method, bytes, deadline) = (input.method, input.bytes.clone(), self.deadline);
        let call = tokio::spawn(async move { call(&tuner, method, &bytes, deadline).await });
        let answered = match tokio::time::timeout(self.deadline + self.answer_slack, call).await {
            Err(_) => {
                // Let the stuck work finish, so that the next input starts on an idle pool and
                // its own figures are its own.
                let _ =
                    tokio::time::timeout(Duration::from_secs(600), tokio::task::spawn_blocking(|| ())).await;
                return Outcome::Finding(Finding::Hang);
            }
            Ok(Err(join)) if join.is_panic() => {
                let payload = join.into_panic();
                let message = payload
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                return Outcome::Finding(Finding::Panic(message));
            }
            Ok(Err(_)) => return Outcome::Finding(Finding::Panic("task aborted".into())),
            Ok(Ok(answered)) => answered,
        };
        let settle = std::time::Instant::now();
        // One blocking thread: this runs only after the call's queued or running work is done.
        let drained =
            tokio::time::timeout(Duration::from_secs(600), tokio::task::spawn_blocking(|| ())).await;
        let overrun = settle.elapsed();
        if drained.is_err() || overrun > self.answer_slack {
            return Outcome::Finding(Finding::Overrun(overrun));
        }
        match answered {
            Some(Ok(())) => Outcome::Answered(Code::Ok),
            Some(Err(status)) if status.code() == Code::Internal => {
                Outcome::Finding(Finding::Internal(status.message().to_owned()))
            }
            Some(Err(status)) => Outcome::Answered(status.code()),
            None => Outcome::Undecodable,
        }
    }
}

fn request<T>(message: T, deadline: Duration) -> Request<T> {
    let mut request = Request::new(message);
    request.extensions_mut().insert(Deadline(tokio::time::Instant::now() + deadline));
    request
}

/// Decodes and calls; `None` when the bytes do not decode.
async fn call(tuner: &Tuner, method: Method, bytes: &[u8], deadline: Duration) -> Option<Result<(), Status>> {
    macro_rules! unary {
        ($ty:ty, $method:ident) => {{
            let message = <$ty>::decode(bytes).ok()?;
            Some(tuner.$method(request(message, deadline)).await.map(|_| ()))
        }};
    }
    macro_rules! streaming {
        ($ty:ty, $method:ident) => {{
            let message = <$ty>::decode(bytes).ok()?;
            Some(match tuner.$method(request(message, deadline)).await {
                Ok(response) => {
                    let mut stream = response.into_inner();
                    // tonic ends the response at the first error item (its status becomes the
                    // trailers), whatever the stream would yield after it.
                    let mut last = Ok(());
                    while let Some(item) = stream.next().await {
                        if let Err(status) = item {
                            last = Err(status);
                            break;
                        }
                    }
                    last
                }
                Err(status) => Err(status),
            })
        }};
    }
    match method {
        Method::Simulate => unary!(SimulateRequest, simulate),
        Method::TuneFormation => unary!(TuneFormationRequest, tune_formation),
        Method::TuneFormationStream => streaming!(TuneFormationRequest, tune_formation_stream),
        Method::TuneGait => unary!(TuneGaitRequest, tune_gait),
        Method::TuneGaitStream => streaming!(TuneGaitRequest, tune_gait_stream),
        Method::TuneMission => unary!(TuneMissionRequest, tune_mission),
        Method::TuneMissionStream => streaming!(TuneMissionRequest, tune_mission_stream),
        Method::PlanPlacement => unary!(PlanPlacementRequest, plan_placement),
        Method::CalibrateDrones => unary!(CalibrateDronesRequest, calibrate_drones),
    }
}

/// The runtime the driver needs: one blocking thread (see the module note).
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).max_blocking_threads(1).enable_all().build()
}

/// Reads a corpus directory: `<Method>-<anything>.bin` files, sorted by name.
pub fn read_corpus(dir: &std::path::Path) -> std::io::Result<Vec<(String, Input)>> {
    let mut entries = Vec::new();
    if !dir.is_dir() {
        return Ok(entries);
    }
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()).map(str::to_owned) else { continue };
        let Some(stem) = name.strip_suffix(".bin") else { continue };
        let method = stem.split('-').next().and_then(Method::from_name).ok_or_else(|| {
            std::io::Error::other(format!("{name}: the file name must start with a method name and '-'"))
        })?;
        entries.push((name, Input { method, bytes: std::fs::read(&path)? }));
    }
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(entries)
}

/// The decoded request of `input`, pretty-printed (or why it does not decode).
pub fn describe(input: &Input) -> String {
    fn show<T: Message + Default + std::fmt::Debug>(bytes: &[u8]) -> String {
        match T::decode(bytes) {
            Ok(m) => {
                let mut s = format!("{m:#?}");
                if s.len() > 20_000 {
                    s.truncate(20_000);
                    s.push_str("\n… (truncated)");
                }
                s
            }
            Err(e) => format!("does not decode: {e}"),
        }
    }
    let b = input.bytes.as_slice();
    match input.method {
        Method::Simulate => show::<SimulateRequest>(b),
        Method::TuneFormation | Method::TuneFormationStream => show::<TuneFormationRequest>(b),
        Method::TuneGait | Method::TuneGaitStream => show::<TuneGaitRequest>(b),
        Method::TuneMission | Method::TuneMissionStream => show::<TuneMissionRequest>(b),
        Method::PlanPlacement => show::<PlanPlacementRequest>(b),
        Method::CalibrateDrones => show::<CalibrateDronesRequest>(b),
    }
}
