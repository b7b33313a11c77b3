//! The store's records, independent of the backend and of the wire contract.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::StoreError;

/// What a study runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum StudyKind {
    /// A formation tuning without a sweep.
    Formation,
    /// A formation sweep over topologies and controllers.
    Sweep,
    /// A gait tuning.
    Gait,
    /// A mission (gait, then formation).
    Mission,
    /// A drone calibration.
    Calibration,
}

/// Where a study is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum StudyState {
    /// Recorded, not yet running (or waiting for a restart to resume it).
    Queued,
    /// Running.
    Running,
    /// Ended with a result.
    Succeeded,
    /// Ended with an error.
    Failed,
    /// Cancelled by a client.
    Cancelled,
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TrialState {
    /// Simulated and scored.
    Complete,
    /// The simulator refused or failed the candidate (objective +∞).
    Failed,
}

macro_rules! text_enum {
    ($ty:ident { $($variant:ident => $text:literal),+ $(,)? }) => {
        impl $ty {
            /// The name stored in the database.
            pub fn as_str(self) -> &'static str {
                match self { $(Self::$variant => $text),+ }
            }

            /// The value of a stored name.
            pub fn parse(text: &str) -> Result<Self, StoreError> {
                match text {
                    $($text => Ok(Self::$variant),)+
                    other => Err(StoreError::Refused(format!(
                        concat!("the store holds an unknown ", stringify!($ty), " {:?} (a newer schema?)"),
                        other
                    ))),
                }
            }
        }
    };
}

text_enum!(StudyKind { Formation => "formation", Sweep => "sweep", Gait => "gait", Mission => "mission", Calibration => "calibration" });
text_enum!(StudyState { Queued => "queued", Running => "running", Succeeded => "succeeded", Failed => "failed", Cancelled => "cancelled" });
text_enum!(TrialState { Complete => "complete", Failed => "failed" });

impl StudyState {
    /// Whether the study has ended.
    pub fn is_done(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }
}

/// A study to record.
#[derive(Debug, Clone, PartialEq)]
pub struct NewStudy {
    /// The study's id (the caller makes it unique, e.g. a time-ordered UUID).
    pub id: String,
    /// The client's idempotency key; empty for none.
    pub request_id: String,
    /// A human-readable name.
    pub display_name: String,
    /// What it runs.
    pub kind: StudyKind,
    /// Labels to find it by.
    pub labels: BTreeMap<String, String>,
    /// The request's seed.
    pub seed: u64,
    /// The encoded start request (the wire message), what a resume re-runs.
    pub request: Vec<u8>,
}

/// The result of [`crate::Store::create_study`].
#[derive(Debug, Clone, PartialEq)]
pub struct Created {
    /// The study (the existing one when `created` is false).
    pub study: Study,
    /// False when the request id was already known.
    pub created: bool,
}

/// An error a study ended with (a gRPC status code and message).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StudyError {
    /// The google.rpc.Code value.
    pub code: i32,
    /// The message.
    pub message: String,
}

/// A recorded study (without its request bytes, trials or result).
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// Its id.
    pub id: String,
    /// The client's idempotency key, or empty.
    pub request_id: String,
    /// Its human-readable name.
    pub display_name: String,
    /// What it runs.
    pub kind: StudyKind,
    /// Its labels.
    pub labels: BTreeMap<String, String>,
    /// Where it is.
    pub state: StudyState,
    /// The request's seed.
    pub seed: u64,
    /// What runs now ("formation", "gait", …).
    pub stage: String,
    /// The predicted evaluation budget.
    pub budget: u64,
    /// Trials recorded.
    pub evaluations: u64,
    /// Lowest finite objective recorded.
    pub best_objective: Option<f64>,
    /// How many times a restart resumed it.
    pub resumed: u32,
    /// Whether a client asked for its cancellation.
    pub cancel_requested: bool,
    /// Created, milliseconds since the Unix epoch.
    pub created_ms: i64,
    /// Last changed, milliseconds since the Unix epoch.
    pub updated_ms: i64,
    /// Set when failed or cancelled.
    pub error: Option<StudyError>,
}

/// One objective evaluation to append. `params` and `terms` keep their order.
#[derive(Debug, Clone, PartialEq)]
pub struct NewTrial {
    /// Which objective: the sweep candidate's index, or 0.
    pub scope: u32,
    /// "search:<start>", "reference", or the gait tuner's phase.
    pub phase: String,
    /// The candidate's parameters by name.
    pub params: Vec<(String, f64)>,
    /// The weighted objective (+∞ when failed).
    pub objective: f64,
    /// The objective's terms by name.
    pub terms: Vec<(String, f64)>,
    /// How it ended.
    pub state: TrialState,
}

/// A recorded trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// Position in the study's log, from 1.
    pub id: u64,
    /// The recorded evaluation.
    pub trial: NewTrial,
    /// When its batch was committed, ms since the epoch.
    pub created_ms: i64,
}

/// A committed batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkpoint {
    /// Trials in the study's log after the batch.
    pub evaluations: u64,
    /// Best objective after the batch.
    pub best_objective: Option<f64>,
    /// When it was committed, ms since the epoch.
    pub at_ms: i64,
}

/// How a study ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// With this encoded response.
    Succeeded(Vec<u8>),
    /// With this error.
    Failed(StudyError),
    /// Cancelled (the message says by whom or why).
    Cancelled(String),
}

/// Which studies to list; every field narrows (None / empty: any).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StudyFilter {
    /// Only this kind.
    pub kind: Option<StudyKind>,
    /// Only this state.
    pub state: Option<StudyState>,
    /// Only studies with every one of these labels.
    pub labels: BTreeMap<String, String>,
}

/// Trial order in a listing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TrialOrder {
    /// By id (evaluation order).
    #[default]
    Id,
    /// By objective ascending, then id (failed trials last).
    Objective,
}

/// Which trials to list; every field narrows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialFilter {
    /// Only this state.
    pub state: Option<TrialState>,
    /// Objective ≥ this.
    pub min_objective: Option<f64>,
    /// Objective ≤ this.
    pub max_objective: Option<f64>,
    /// Only this scope.
    pub scope: Option<u32>,
    /// Only phases starting with this (empty: any).
    pub phase_prefix: String,
    /// Order of the listing.
    pub order: TrialOrder,
}

/// One page's request: its size and the opaque token of the previous page's end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PageRequest {
    /// At most this many items.
    pub size: usize,
    /// Empty for the first page.
    pub token: String,
}

/// One page of items and the token of the next (empty on the last).
#[derive(Debug, Clone, PartialEq)]
pub struct Page<T> {
    /// The items.
    pub items: Vec<T>,
    /// Pass back for the next page; empty on the last.
    pub next_token: String,
}

/// One page of trials with the total matching count.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialPage {
    /// The page.
    pub page: Page<Trial>,
    /// Trials matching the filter over all pages.
    pub total: u64,
}

/// An improvement of a study's best objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvergencePoint {
    /// The trial id at which it improved.
    pub evaluation: u64,
    /// The new best objective.
    pub best_objective: f64,
}
