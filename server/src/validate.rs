//! Request validation on the wire types: every problem found is collected with the path of the
//! field it is in, then reported as `INVALID_ARGUMENT` with a `google.rpc.BadRequest`, or as
//! `RESOURCE_EXHAUSTED` with a `google.rpc.QuotaFailure` when the request is well-formed but
//! past a server limit. Nothing here panics on any input.
//!
//! Paths follow the proto field names, e.g. `leader.samples.samples[3].t`.

mod requests;
mod robot;
mod swarm;

use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

pub use requests::{calibrate_drones, plan_placement, simulate, tune_formation, tune_gait, tune_mission};
pub use robot::{gait_params, robot, walk_scenario};
pub use swarm::{swarm_setup, topology, trajectory};

/// One bad field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldViolation {
    /// Path of the field in the request, e.g. `swarm.topology.edges.edges[2].b`.
    pub field: String,
    /// What is wrong with it, with the offending value.
    pub description: String,
}

/// One server limit a request goes past.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QuotaViolation {
    /// The limit's name and the field that exceeds it, e.g. `max_followers: swarm.topology`.
    pub subject: String,
    /// The requested amount against the limit.
    pub description: String,
}

/// Why a request is refused before any work starts.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Rejection {
    /// Bad input (`INVALID_ARGUMENT`).
    #[error("invalid request: {}", summary(violations.iter().map(|v| (&v.field, &v.description))))]
    Invalid {
        /// Every bad field found.
        violations: Vec<FieldViolation>,
    },
    /// Past a server limit (`RESOURCE_EXHAUSTED`).
    #[error("request exceeds server limits: {}", summary(violations.iter().map(|v| (&v.subject, &v.description))))]
    OverLimit {
        /// Every limit exceeded.
        violations: Vec<QuotaViolation>,
    },
}

/// Collects violations while a request is walked.
#[derive(Debug, Default)]
pub struct Report {
    invalid: Vec<FieldViolation>,
    over_limit: Vec<QuotaViolation>,
}

impl Report {
    /// An empty report.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a bad field.
    pub fn invalid(&mut self, field: impl Into<String>, description: impl Into<String>) {
        self.invalid.push(FieldViolation { field: field.into(), description: description.into() });
    }

    /// Records a limit the request goes past.
    pub fn over_limit(&mut self, limit: &str, field: &str, description: impl Into<String>) {
        self.over_limit
            .push(QuotaViolation { subject: format!("{limit}: {field}"), description: description.into() });
    }

    /// Whether nothing is wrong so far.
    pub fn is_clean(&self) -> bool {
        self.invalid.is_empty() && self.over_limit.is_empty()
    }

    /// Bad input wins over limits: a request that is wrong must be fixed whatever the limits.
    pub fn finish(self) -> Result<(), Rejection> {
        if !self.invalid.is_empty() {
            Err(Rejection::Invalid { violations: self.invalid })
        } else if !self.over_limit.is_empty() {
            Err(Rejection::OverLimit { violations: self.over_limit })
        } else {
            Ok(())
        }
    }

    /// A required message field that is absent.
    pub fn missing(&mut self, field: impl Into<String>) {
        self.invalid(field, "is required");
    }

    /// `value` must be finite.
    pub fn finite(&mut self, field: impl Into<String>, value: f64) -> bool {
        let ok = value.is_finite();
        if !ok {
            self.invalid(field, format!("must be a finite number, got {value}"));
        }
        ok
    }

    /// `value` must be finite and > 0.
    pub fn positive(&mut self, field: impl Into<String>, value: f64) -> bool {
        let ok = value.is_finite() && value > 0.0;
        if !ok {
            self.invalid(field, format!("must be finite and > 0, got {value}"));
        }
        ok
    }

    /// `value` must be finite and >= 0.
    pub fn non_negative(&mut self, field: impl Into<String>, value: f64) -> bool {
        let ok = value.is_finite() && value >= 0.0;
        if !ok {
            self.invalid(field, format!("must be finite and >= 0, got {value}"));
        }
        ok
    }

    /// `value` must lie in the closed interval [lo, hi].
    pub fn within(&mut self, field: impl Into<String>, value: f64, lo: f64, hi: f64) -> bool {
        let ok = value.is_finite() && (lo..=hi).contains(&value);
        if !ok {
            self.invalid(field, format!("must be in [{lo}, {hi}], got {value}"));
        }
        ok
    }

    /// `value` must lie in the open interval (lo, hi).
    pub fn strictly_within(&mut self, field: impl Into<String>, value: f64, lo: f64, hi: f64) -> bool {
        let ok = value.is_finite() && value > lo && value < hi;
        if !ok {
            self.invalid(field, format!("must be in ({lo}, {hi}), got {value}"));
        }
        ok
    }

    /// An optional value, checked only when present.
    pub fn opt(&mut self, field: &str, value: Option<f64>, check: fn(&mut Self, String, f64) -> bool) {
        if let Some(v) = value {
            check(self, field.to_owned(), v);
        }
    }

    /// An enum field must hold a known, specified value.
    pub fn known_enum<E: TryFrom<i32>>(
        &mut self,
        field: impl Into<String>,
        value: i32,
        allow_unspecified: bool,
    ) {
        if E::try_from(value).is_err() {
            self.invalid(field, format!("unknown enum value {value}"));
        } else if value == 0 && !allow_unspecified {
            self.invalid(field, "must be specified (not the UNSPECIFIED value)");
        }
    }

    /// A range [min, max] of a tuned variable: finite, min <= max, and inside [lo, hi].
    pub fn range(&mut self, field: &str, range: &swarmgear_proto::v1::Range, lo: f64, hi: f64) {
        let min_ok = self.within(format!("{field}.min"), range.min, lo, hi);
        let max_ok = self.within(format!("{field}.max"), range.max, lo, hi);
        if min_ok && max_ok && range.min > range.max {
            self.invalid(field.to_owned(), format!("min {} is above max {}", range.min, range.max));
        }
    }

    /// A point with finite coordinates.
    pub fn vec3(&mut self, field: &str, v: &swarmgear_proto::v1::Vec3) -> bool {
        let ok = [v.x, v.y, v.z].iter().all(|c| c.is_finite());
        if !ok {
            self.invalid(
                field.to_owned(),
                format!("must have finite coordinates, got ({}, {}, {})", v.x, v.y, v.z),
            );
        }
        ok
    }

    /// A required point with finite coordinates.
    pub fn req_vec3(&mut self, field: &str, v: Option<&swarmgear_proto::v1::Vec3>) -> bool {
        match v {
            Some(v) => self.vec3(field, v),
            None => {
                self.missing(field.to_owned());
                false
            }
        }
    }
}

impl From<Rejection> for Status {
    fn from(rejection: Rejection) -> Self {
        let message = rejection.to_string();
        match rejection {
            Rejection::Invalid { violations } => {
                let mut details = ErrorDetails::new();
                for v in violations {
                    details.add_bad_request_violation(v.field, v.description);
                }
                Status::with_error_details(Code::InvalidArgument, message, details)
            }
            Rejection::OverLimit { violations } => {
                let mut details = ErrorDetails::new();
                for v in violations {
                    details.add_quota_failure_violation(v.subject, v.description);
                }
                Status::with_error_details(Code::ResourceExhausted, message, details)
            }
        }
    }
}

/// The first few problems in one line; the status details carry all of them.
fn summary<'a>(items: impl Iterator<Item = (&'a String, &'a String)>) -> String {
    const SHOWN: usize = 3;
    let items: Vec<_> = items.collect();
    let mut text = items.iter().take(SHOWN).map(|(f, d)| format!("{f} {d}")).collect::<Vec<_>>().join("; ");
    if items.len() > SHOWN {
        text.push_str(&format!("; and {} more", items.len() - SHOWN));
    }
    text
}

/// Joins a field path and a child name.
pub(crate) fn path(parent: &str, child: &str) -> String {
    if parent.is_empty() { child.to_owned() } else { format!("{parent}.{child}") }
}

#[cfg(test)]
mod tests {
    use swarmgear_proto::v1::Range;

    use super::*;

    #[test]
    fn a_clean_report_finishes_ok() {
        let mut report = Report::new();
        assert!(report.positive("a", 1.0));
        assert!(report.non_negative("b", 0.0));
        assert!(report.within("c", 0.5, 0.0, 1.0));
        assert!(report.is_clean());
        assert_eq!(report.finish(), Ok(()));
    }

    #[test]
    fn nan_and_signs_are_named() {
        let mut report = Report::new();
        report.positive("x.nan", f64::NAN);
        report.positive("x.zero", 0.0);
        report.non_negative("x.neg", -1e-9);
        report.finite("x.inf", f64::INFINITY);
        report.strictly_within("x.edge", 1.0, 0.0, 1.0);
        let Err(Rejection::Invalid { violations }) = report.finish() else { panic!("expected invalid") };
        let fields: Vec<&str> = violations.iter().map(|v| v.field.as_str()).collect();
        assert_eq!(fields, ["x.nan", "x.zero", "x.neg", "x.inf", "x.edge"]);
        assert!(violations[0].description.contains("NaN"), "{}", violations[0].description);
    }

    #[test]
    fn ranges_must_be_ordered_and_inside() {
        let mut report = Report::new();
        report.range("b.ok", &Range { min: 1.0, max: 2.0 }, 0.0, 10.0);
        report.range("b.swapped", &Range { min: 3.0, max: 2.0 }, 0.0, 10.0);
        report.range("b.outside", &Range { min: -1.0, max: 2.0 }, 0.0, 10.0);
        let Err(Rejection::Invalid { violations }) = report.finish() else { panic!("expected invalid") };
        let fields: Vec<&str> = violations.iter().map(|v| v.field.as_str()).collect();
        assert_eq!(fields, ["b.swapped", "b.outside.min"]);
    }

    #[test]
    fn invalid_beats_over_limit() {
        let mut report = Report::new();
        report.over_limit("max_followers", "swarm.topology", "500 followers, limit 100");
        report.invalid("seed", "bad");
        assert!(matches!(report.finish(), Err(Rejection::Invalid { .. })));
    }

    #[test]
    fn status_carries_bad_request_details() {
        let mut report = Report::new();
        report.invalid("leader.samples.samples[1].t", "is not after the previous time");
        let status = Status::from(report.finish().expect_err("invalid"));
        assert_eq!(status.code(), Code::InvalidArgument);
        assert!(status.message().contains("leader.samples.samples[1].t"), "{}", status.message());
        let bad = status.get_details_bad_request().expect("BadRequest detail");
        assert_eq!(bad.field_violations.len(), 1);
        assert_eq!(bad.field_violations[0].field, "leader.samples.samples[1].t");
    }

    #[test]
    fn status_carries_quota_details() {
        let mut report = Report::new();
        report.over_limit("max_evaluations", "tuning.budget.evaluations", "1000000 requested, limit 100000");
        let status = Status::from(report.finish().expect_err("over limit"));
        assert_eq!(status.code(), Code::ResourceExhausted);
        let quota = status.get_details_quota_failure().expect("QuotaFailure detail");
        assert_eq!(quota.violations[0].subject, "max_evaluations: tuning.budget.evaluations");
    }

    #[test]
    fn summary_is_capped() {
        let mut report = Report::new();
        for k in 0..5 {
            report.invalid(format!("f{k}"), "bad");
        }
        let text = report.finish().expect_err("invalid").to_string();
        assert!(text.ends_with("; and 2 more"), "{text}");
    }
}
