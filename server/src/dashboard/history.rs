//! `GET /api/v1/studies/{id}/history?after=&max_points=`: a study's trials as columns (ids,
//! scopes, phases, objectives, each parameter and term), the shape the page's charts take, read
//! after a cursor so a running study's page fetches only what is new.
//!
//! A long log is reduced to about `max_points` trials before it leaves the server: every trial
//! that improved the best objective (so the best-so-far curve drawn from the reduced points is
//! exact), and in each of `max_points / 2` equal buckets of the log its lowest and highest finite
//! objective (so the current-objective envelope keeps its shape). `reduced` says when it was.

use std::collections::HashMap;

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use serde_json::{Value, json};
use swarmgear_store::Trial;

use swarmgear_proto::v1::study_service_server::StudyService;

use super::api::{ApiResult, Params, study_name};
use super::{Access, ApiError, Dashboard, authorize};
use crate::studies::store_status;

/// Default and largest `max_points`.
const MAX_POINTS: (usize, usize) = (5000, 100_000);

pub(super) async fn route(
    State(d): State<Dashboard>,
    headers: HeaderMap,
    Path(id): Path<String>,
    Query(pairs): Query<Vec<(String, String)>>,
) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let p = Params::new(pairs, &["after", "max_points"])?;
    let after: u64 = p.parse("after", "a trial id (a non-negative integer)")?.unwrap_or(0);
    let max_points = match p.parse::<usize>("max_points", "a positive integer")? {
        None => MAX_POINTS.0,
        Some(n) if (2..=MAX_POINTS.1).contains(&n) => n,
        Some(n) => {
            return Err(ApiError::invalid("max_points", &format!("must be 2 to {}, got {n}", MAX_POINTS.1)));
        }
    };
    let name = study_name(&id);
    // The service's own check of the name (and a 404 for an unknown study, not an empty log).
    let study = d
        .studies
        .get_study(tonic::Request::new(swarmgear_proto::v1::GetStudyRequest { name: name.clone() }))
        .await?;
    let store = d.studies.store()?;
    // The whole log's objectives (one column), then only the kept trials in full: decoding every
    // trial's parameters is what a long log's page cannot afford.
    let log = store.trial_objectives(&id, after).await.map_err(|e| store_status(&e))?;
    let objectives: Vec<f64> = log.iter().map(|&(_, o)| o).collect();
    let kept: Vec<u64> = keep(&objectives, max_points).into_iter().map(|i| log[i].0).collect();
    let trials = store.trials_by_id(&id, &kept).await.map_err(|e| store_status(&e))?;
    let last = log.last().map_or(after, |&(trial, _)| trial);
    let evaluations = study.into_inner().evaluations;
    Ok(Json(columns(&name, Log { after, last, count: log.len(), evaluations }, &trials)))
}

/// Where the returned trials sit in the study's log.
#[derive(Debug, Clone, Copy)]
struct Log {
    /// The cursor asked for.
    after: u64,
    /// The last trial id read (the next cursor).
    last: u64,
    /// Trials after the cursor.
    count: usize,
    /// The study's evaluations.
    evaluations: u64,
}

/// Which of `objectives` (in log order) a reduction to about `max_points` keeps, ascending.
pub(super) fn keep(objectives: &[f64], max_points: usize) -> Vec<usize> {
    let n = objectives.len();
    if n <= max_points {
        return (0..n).collect();
    }
    let mut kept = vec![false; n];
    let mut best = f64::INFINITY;
    for (i, &o) in objectives.iter().enumerate() {
        if o < best {
            best = o;
            kept[i] = true;
        }
    }
    let buckets = (max_points / 2).max(1);
    let size = n.div_ceil(buckets);
    for start in (0..n).step_by(size) {
        let bucket = start..(start + size).min(n);
        let finite = || bucket.clone().filter(|&i| objectives[i].is_finite());
        let lowest = finite().min_by(|&a, &b| objectives[a].total_cmp(&objectives[b]));
        let highest = finite().max_by(|&a, &b| objectives[a].total_cmp(&objectives[b]));
        for i in [lowest, highest].into_iter().flatten() {
            kept[i] = true;
        }
    }
    kept[0] = true;
    kept[n - 1] = true;
    (0..n).filter(|&i| kept[i]).collect()
}

/// A finite number, or JSON null (a failed trial's +∞, a parameter a trial does not have).
fn number(value: Option<f64>) -> Value {
    value.filter(|v| v.is_finite()).map_or(Value::Null, Value::from)
}

/// Names in first-seen order, and each name's column.
fn index_names<'a>(
    lists: impl Iterator<Item = &'a [(String, f64)]>,
) -> (Vec<String>, HashMap<String, usize>) {
    let mut names = Vec::new();
    let mut index = HashMap::new();
    for list in lists {
        for (name, _) in list {
            if !index.contains_key(name) {
                index.insert(name.clone(), names.len());
                names.push(name.clone());
            }
        }
    }
    (names, index)
}

/// One column per name over the kept trials.
fn named_columns(kept: &[&Trial], pick: fn(&Trial) -> &[(String, f64)]) -> (Vec<String>, Vec<Value>) {
    let (names, index) = index_names(kept.iter().map(|t| pick(t)));
    let mut columns = vec![vec![Value::Null; kept.len()]; names.len()];
    for (row, trial) in kept.iter().enumerate() {
        for (name, value) in pick(trial) {
            columns[index[name]][row] = number(Some(*value));
        }
    }
    (names, columns.into_iter().map(Value::from).collect())
}

/// The response body for the `kept` trials of a log.
fn columns(name: &str, log: Log, kept: &[Trial]) -> Value {
    let mut phases: Vec<&str> = Vec::new();
    let phase_index: Vec<usize> = kept
        .iter()
        .map(|t| match phases.iter().position(|p| *p == t.trial.phase) {
            Some(i) => i,
            None => {
                phases.push(&t.trial.phase);
                phases.len() - 1
            }
        })
        .collect();
    let kept: Vec<&Trial> = kept.iter().collect();
    let (param_names, params) = named_columns(&kept, |t| &t.trial.params);
    let (term_names, terms) = named_columns(&kept, |t| &t.trial.terms);
    json!({
        "study": name,
        "after": log.after,
        "last": log.last,
        "count": log.count,
        "evaluations": log.evaluations,
        "reduced": kept.len() < log.count,
        "phases": phases,
        "paramNames": param_names,
        "termNames": term_names,
        "trials": {
            "id": kept.iter().map(|t| t.id).collect::<Vec<_>>(),
            "scope": kept.iter().map(|t| t.trial.scope).collect::<Vec<_>>(),
            "phase": phase_index,
            "state": kept.iter().map(|t| t.trial.state.as_str()).collect::<Vec<_>>(),
            "objective": kept.iter().map(|t| number(Some(t.trial.objective))).collect::<Vec<_>>(),
            "params": params,
            "terms": terms,
        },
    })
}

#[cfg(test)]
mod tests {
    use swarmgear_store::{NewTrial, TrialState};

    use super::*;

    fn trial(id: u64, objective: f64, params: &[(&str, f64)]) -> Trial {
        Trial {
            id,
            trial: NewTrial {
                scope: 0,
                phase: if id.is_multiple_of(2) { "search:0".into() } else { "search:1".into() },
                params: params.iter().map(|(n, v)| ((*n).to_owned(), *v)).collect(),
                objective,
                terms: vec![("error".into(), objective / 2.0)],
                state: if objective.is_finite() { TrialState::Complete } else { TrialState::Failed },
            },
            created_ms: 0,
        }
    }

    #[test]
    fn a_short_log_is_kept_whole() {
        assert_eq!(keep(&[3.0, 2.0, 5.0], 10), vec![0, 1, 2]);
    }

    #[test]
    fn a_reduction_keeps_every_improvement_and_each_buckets_extremes() {
        // A noisy descent: objective 1000 − i plus a spike every 7 trials.
        let objectives: Vec<f64> =
            (0..10_000).map(|i| if i % 7 == 3 { 1e6 } else { 1000.0 - (i as f64) * 0.05 }).collect();
        let kept = keep(&objectives, 200);
        assert!(kept.len() < 10_000 && kept.windows(2).all(|w| w[0] < w[1]));
        // The best-so-far curve over the kept points equals the full log's at every kept point.
        let mut best_full = f64::INFINITY;
        let full: Vec<f64> = objectives
            .iter()
            .map(|&o| {
                best_full = best_full.min(o);
                best_full
            })
            .collect();
        let mut best = f64::INFINITY;
        for &i in &kept {
            best = best.min(objectives[i]);
            assert_eq!(best, full[i], "best-so-far differs at trial {i}");
        }
        // Each bucket's spike (the highest) survives.
        let size = 10_000usize.div_ceil(100);
        for start in (0..10_000).step_by(size) {
            assert!(
                kept.iter().any(|&i| (start..start + size).contains(&i) && objectives[i] == 1e6),
                "bucket {start}"
            );
        }
    }

    #[test]
    fn columns_hold_names_in_order_and_nulls_for_what_a_trial_lacks() {
        let trials = vec![
            trial(1, 4.0, &[("omega_n", 2.0), ("k_v", -1.0)]),
            trial(2, f64::INFINITY, &[("omega_n", 3.0)]),
            trial(3, 1.5, &[("k_v", -2.0), ("gain", 0.5)]),
        ];
        let body = columns("studies/x", Log { after: 0, last: 3, count: 3, evaluations: 3 }, &trials);
        assert_eq!(body["paramNames"], json!(["omega_n", "k_v", "gain"]));
        assert_eq!(
            body["trials"]["params"],
            json!([[2.0, 3.0, null], [-1.0, null, -2.0], [null, null, 0.5]])
        );
        assert_eq!(body["trials"]["objective"], json!([4.0, null, 1.5]));
        assert_eq!(body["trials"]["state"], json!(["complete", "failed", "complete"]));
        assert_eq!(body["phases"], json!(["search:1", "search:0"]));
        assert_eq!(body["trials"]["phase"], json!([0, 1, 0]));
        assert_eq!((body["last"].clone(), body["reduced"].clone()), (json!(3), json!(false)));
    }
}
