//! What both backends store the same way: rows and their records, JSON columns, page tokens,
//! and the checks on values the store cannot hold faithfully.

use std::collections::BTreeMap;

use serde_json::Value;

use crate::{
    StoreError, Study, StudyError, StudyKind, StudyState, Trial, TrialFilter, TrialOrder, TrialState,
};

/// The `studies` columns every study query selects, in [`StudyRow`]'s order.
pub(crate) const STUDY_COLUMNS: &str = "id, request_id, display_name, kind, labels, state, seed, stage, budget, \
     evaluations, best_objective, resumed, cancel_requested, created_ms, updated_ms, error_code, error_message";

/// The `trials` columns every trial query selects, in [`TrialRow`]'s order.
pub(crate) const TRIAL_COLUMNS: &str = "id, scope, phase, params, objective, terms, state, created_ms";

/// Trials per multi-row INSERT: 9 bound values each, well inside SQLite's 32 766 and
/// PostgreSQL's 65 535 parameters per statement.
pub(crate) const TRIALS_PER_INSERT: usize = 1000;

/// Page size when the request says 0.
pub(crate) const DEFAULT_PAGE_SIZE: usize = 100;

/// A `studies` row as stored.
#[derive(Debug, sqlx::FromRow)]
pub(crate) struct StudyRow {
    id: String,
    request_id: String,
    display_name: String,
    kind: String,
    labels: String,
    state: String,
    seed: i64,
    stage: String,
    budget: i64,
    evaluations: i64,
    best_objective: Option<f64>,
    resumed: i64,
    cancel_requested: bool,
    created_ms: i64,
    updated_ms: i64,
    error_code: Option<i64>,
    error_message: Option<String>,
}

impl StudyRow {
    /// The record, or `Refused` for a row this build cannot read.
    pub(crate) fn into_study(self) -> Result<Study, StoreError> {
        let labels: BTreeMap<String, String> = serde_json::from_str(&self.labels)
            .map_err(|e| corrupt(format!("study {}'s labels: {e}", self.id)))?;
        let error = match (self.error_code, self.error_message) {
            (Some(code), message) => {
                Some(StudyError { code: code as i32, message: message.unwrap_or_default() })
            }
            (None, _) => None,
        };
        Ok(Study {
            kind: StudyKind::parse(&self.kind)?,
            state: StudyState::parse(&self.state)?,
            seed: self.seed as u64,
            budget: self.budget as u64,
            evaluations: self.evaluations as u64,
            best_objective: self.best_objective,
            resumed: self.resumed as u32,
            cancel_requested: self.cancel_requested,
            created_ms: self.created_ms,
            updated_ms: self.updated_ms,
            stage: self.stage,
            display_name: self.display_name,
            request_id: self.request_id,
            labels,
            error,
            id: self.id,
        })
    }
}

/// A `trials` row as stored.
#[derive(Debug, sqlx::FromRow)]
pub(crate) struct TrialRow {
    id: i64,
    scope: i64,
    phase: String,
    params: String,
    objective: f64,
    terms: String,
    state: String,
    created_ms: i64,
}

impl TrialRow {
    /// The record, or `Refused` for a row this build cannot read.
    pub(crate) fn into_trial(self) -> Result<Trial, StoreError> {
        Ok(Trial {
            id: self.id as u64,
            created_ms: self.created_ms,
            trial: crate::NewTrial {
                scope: self.scope as u32,
                phase: self.phase,
                params: decode_pairs(&self.params)?,
                objective: self.objective,
                terms: decode_pairs(&self.terms)?,
                state: TrialState::parse(&self.state)?,
            },
        })
    }
}

fn corrupt(what: String) -> StoreError {
    StoreError::Refused(format!("the store holds unreadable data: {what}"))
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Labels as a JSON object (sorted by key).
pub(crate) fn encode_labels(labels: &BTreeMap<String, String>) -> String {
    serde_json::to_string(labels).expect("string maps always serialise")
}

/// Named values as a JSON list of `[name, value]`, in order. Finite values are JSON numbers
/// (serde_json writes the shortest representation that reads back to the same bits, and the
/// `float_roundtrip` feature makes it read back exactly); ±∞ and NaN, which JSON has no number
/// for, are the strings "inf", "-inf" and "nan".
pub(crate) fn encode_pairs(pairs: &[(String, f64)]) -> String {
    let list: Vec<Value> = pairs
        .iter()
        .map(|(name, value)| {
            let value = match serde_json::Number::from_f64(*value) {
                Some(number) => Value::Number(number),
                None if value.is_nan() => Value::String("nan".into()),
                None if *value > 0.0 => Value::String("inf".into()),
                None => Value::String("-inf".into()),
            };
            Value::Array(vec![Value::String(name.clone()), value])
        })
        .collect();
    Value::Array(list).to_string()
}

/// The inverse of [`encode_pairs`].
pub(crate) fn decode_pairs(text: &str) -> Result<Vec<(String, f64)>, StoreError> {
    let bad = || corrupt(format!("named values {text:?}"));
    let Value::Array(list) = serde_json::from_str(text).map_err(|_| bad())? else { return Err(bad()) };
    list.into_iter()
        .map(|pair| match pair {
            Value::Array(pair) => match pair.as_slice() {
                [Value::String(name), Value::Number(n)] => Ok((name.clone(), n.as_f64().ok_or_else(bad)?)),
                [Value::String(name), Value::String(s)] => {
                    let value = match s.as_str() {
                        "inf" => f64::INFINITY,
                        "-inf" => f64::NEG_INFINITY,
                        "nan" => f64::NAN,
                        _ => return Err(bad()),
                    };
                    Ok((name.clone(), value))
                }
                _ => Err(bad()),
            },
            _ => Err(bad()),
        })
        .collect()
}

/// Checks a batch holds only objectives the store can order (NaN has no place in an
/// objective-ordered listing or a running minimum).
pub(crate) fn check_batch(trials: &[crate::NewTrial]) -> Result<(), StoreError> {
    match trials.iter().position(|t| t.objective.is_nan()) {
        Some(i) => Err(StoreError::Invalid(format!(
            "trial {i} of the batch has a NaN objective: record a failed candidate as +inf"
        ))),
        None => Ok(()),
    }
}

/// The lowest finite objective of a batch.
pub(crate) fn batch_best(trials: &[crate::NewTrial]) -> Option<f64> {
    trials.iter().map(|t| t.objective).filter(|o| o.is_finite()).reduce(f64::min)
}

/// The trials of a batch whose first id is `first` that improve the running best `best`
/// (finite and lower, or the first finite): `(id, objective)`.
pub(crate) fn improvements(mut best: Option<f64>, first: i64, trials: &[crate::NewTrial]) -> Vec<(i64, f64)> {
    let mut out = Vec::new();
    for (i, t) in trials.iter().enumerate() {
        if t.objective.is_finite() && best.is_none_or(|b| t.objective < b) {
            best = Some(t.objective);
            out.push((first + i as i64, t.objective));
        }
    }
    out
}

/// The lower of two optional bests.
pub(crate) fn lower(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(if b < a { b } else { a }),
        (a, None) => a,
        (None, b) => b,
    }
}

/// A page size: 0 means [`DEFAULT_PAGE_SIZE`].
pub(crate) fn page_size(size: usize) -> usize {
    if size == 0 { DEFAULT_PAGE_SIZE } else { size }
}

/// A `LIKE` pattern matching strings that start with `prefix` (escape character `\`).
pub(crate) fn like_prefix(prefix: &str) -> String {
    let mut pattern = String::with_capacity(prefix.len() + 1);
    for c in prefix.chars() {
        if matches!(c, '\\' | '%' | '_') {
            pattern.push('\\');
        }
        pattern.push(c);
    }
    pattern.push('%');
    pattern
}

/// Whether a trial filter narrows nothing (then the total is the study's evaluation count).
pub(crate) fn is_unfiltered(filter: &TrialFilter) -> bool {
    filter.state.is_none()
        && filter.min_objective.is_none()
        && filter.max_objective.is_none()
        && filter.scope.is_none()
        && filter.phase_prefix.is_empty()
}

/// Checks a trial filter's bounds are numbers.
pub(crate) fn check_trial_filter(filter: &TrialFilter) -> Result<(), StoreError> {
    if filter.min_objective.is_some_and(f64::is_nan) || filter.max_objective.is_some_and(f64::is_nan) {
        return Err(StoreError::Invalid("an objective bound is NaN".into()));
    }
    Ok(())
}

fn bad_token(token: &str) -> StoreError {
    StoreError::Invalid(format!("malformed page token {token:?}"))
}

/// The token after a study: its `(created_ms, id)`.
pub(crate) fn study_token(study: &Study) -> String {
    format!("s1.{}.{}", study.created_ms, study.id)
}

/// The `(created_ms, id)` a study token holds; `None` for the first page.
pub(crate) fn parse_study_token(token: &str) -> Result<Option<(i64, String)>, StoreError> {
    if token.is_empty() {
        return Ok(None);
    }
    let mut parts = token.splitn(3, '.');
    match (parts.next(), parts.next(), parts.next()) {
        (Some("s1"), Some(ms), Some(id)) => {
            Ok(Some((ms.parse().map_err(|_| bad_token(token))?, id.to_owned())))
        }
        _ => Err(bad_token(token)),
    }
}

/// Where a trial listing resumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum TrialCursor {
    /// After this id (id order).
    Id(i64),
    /// After this `(objective, id)` (objective order).
    Objective(f64, i64),
}

/// The token after a trial in a listing of this order (objectives by their bits: exact).
pub(crate) fn trial_token(order: TrialOrder, trial: &Trial) -> String {
    match order {
        TrialOrder::Id => id_token(trial.id),
        TrialOrder::Objective => format!("o1.{:016x}.{}", trial.trial.objective.to_bits(), trial.id),
    }
}

/// The token after trial `id` in an id-ordered listing.
pub(crate) fn id_token(id: u64) -> String {
    format!("i1.{id}")
}

/// The cursor a trial token holds, which must be of the listing's order; `None` for the first page.
pub(crate) fn parse_trial_token(order: TrialOrder, token: &str) -> Result<Option<TrialCursor>, StoreError> {
    if token.is_empty() {
        return Ok(None);
    }
    let parts: Vec<&str> = token.split('.').collect();
    let cursor = match (order, parts.as_slice()) {
        (TrialOrder::Id, ["i1", id]) => id.parse().ok().map(TrialCursor::Id),
        (TrialOrder::Objective, ["o1", bits, id]) if bits.len() == 16 => {
            match (u64::from_str_radix(bits, 16), id.parse()) {
                (Ok(bits), Ok(id)) => Some(TrialCursor::Objective(f64::from_bits(bits), id)),
                _ => None,
            }
        }
        _ => None,
    };
    match cursor {
        Some(TrialCursor::Objective(o, _)) if o.is_nan() => Err(bad_token(token)),
        Some(cursor) => Ok(Some(cursor)),
        None => Err(bad_token(token)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_round_trip_bit_exactly() {
        let values = [1.0 / 3.0, 1e-308, 0.1 + 0.2, -0.0, 5e-324, f64::MAX, f64::INFINITY, f64::NEG_INFINITY];
        let pairs: Vec<(String, f64)> =
            values.iter().enumerate().map(|(i, v)| (format!("p{i}"), *v)).collect();
        let back = decode_pairs(&encode_pairs(&pairs)).unwrap();
        for ((n, a), (m, b)) in pairs.iter().zip(&back) {
            assert_eq!(n, m);
            assert_eq!(a.to_bits(), b.to_bits(), "{n}: {a:e} came back as {b:e}");
        }
        assert!(decode_pairs(&encode_pairs(&[("x".into(), f64::NAN)])).unwrap()[0].1.is_nan());
    }

    #[test]
    fn like_prefix_escapes_wildcards() {
        assert_eq!(like_prefix("search:1_0%\\"), "search:1\\_0\\%\\\\%");
    }

    #[test]
    fn malformed_tokens_are_invalid() {
        for token in ["x", "i1", "i1.x", "o1.zz.3", "s1.3", "o1.7ff8000000000000.1"] {
            let order = if token.starts_with('o') { TrialOrder::Objective } else { TrialOrder::Id };
            let trial = parse_trial_token(order, token);
            let study = parse_study_token(token);
            assert!(trial.is_err() || study.is_err(), "{token}");
        }
        assert!(matches!(parse_trial_token(TrialOrder::Objective, "i1.3"), Err(StoreError::Invalid(_))));
        assert_eq!(parse_trial_token(TrialOrder::Id, "i1.42").unwrap(), Some(TrialCursor::Id(42)));
    }
}
