//! `swarmgear.v1.StudyService` and the standard `google.longrunning.Operations` over
//! [`Studies`]. A server started without a store answers both with FAILED_PRECONDITION.

use std::time::Duration;

use swarmgear_proto::google::longrunning::operations_server::Operations;
use swarmgear_proto::google::longrunning::{
    CancelOperationRequest, DeleteOperationRequest, GetOperationRequest, ListOperationsRequest,
    ListOperationsResponse, Operation, WaitOperationRequest,
};
use swarmgear_proto::v1;
use swarmgear_proto::v1::study_service_server::StudyService;
use swarmgear_store::{PageRequest, StudyFilter, TrialFilter};
use tonic::{Request, Response, Status};

use crate::service::invalid;
use crate::studies::wire::{self, parse_name};
use crate::studies::{Studies, store_status};

/// Default and largest `ListStudies` / `ListOperations` page.
const STUDY_PAGE: (usize, usize) = (50, 1000);
/// Default and largest `ListTrials` page.
const TRIAL_PAGE: (usize, usize) = (100, 10_000);
/// Default and longest `WaitOperation` timeout.
const WAIT: (Duration, Duration) = (Duration::from_secs(60), Duration::from_secs(600));
/// Most convergence points a summary carries.
const CONVERGENCE_POINTS: usize = 256;

/// The studies and operations services (one value serves both).
#[derive(Debug, Clone)]
pub struct StudyApi {
    studies: Option<Studies>,
    /// Why there are no studies, when a store was asked for but could not be used.
    problem: Option<String>,
}

impl StudyApi {
    /// Services over `studies`, or refusing every call (with `problem` as the reason when a
    /// store was configured but could not be opened).
    pub fn new(studies: Option<Studies>, problem: Option<String>) -> Self {
        Self { studies, problem }
    }

    /// The study store, or why there is none (the services' FAILED_PRECONDITION).
    pub fn store(&self) -> Result<&std::sync::Arc<dyn swarmgear_store::Store>, Status> {
        self.studies().map(Studies::store)
    }

    fn studies(&self) -> Result<&Studies, Status> {
        self.studies.as_ref().ok_or_else(|| match &self.problem {
            Some(reason) => Status::failed_precondition(crate::status::cap_message(reason)),
            None => Status::failed_precondition(
                "this server runs without a study store (start it with --store URL)",
            ),
        })
    }
}

fn page(size: i32, token: &str, (default, max): (usize, usize), field: &str) -> Result<PageRequest, Status> {
    let size = match usize::try_from(size) {
        Ok(0) => default,
        Ok(n) if n <= max => n,
        _ => return Err(invalid(field, &format!("must be between 0 and {max}, got {size}"))),
    };
    Ok(PageRequest { size, token: token.to_owned() })
}

fn finite_or_absent(v: Option<f64>, field: &str) -> Result<Option<f64>, Status> {
    match v {
        Some(x) if x.is_nan() => Err(invalid(field, "must be a number, got NaN")),
        other => Ok(other),
    }
}

/// A `ListOperations` filter: empty, or `state=NAME` / `kind=NAME` terms joined by ` AND `.
fn operations_filter(filter: &str) -> Result<StudyFilter, Status> {
    let mut out = StudyFilter::default();
    for term in filter.split(" AND ").map(str::trim).filter(|t| !t.is_empty()) {
        let bad = || {
            invalid(
                "filter",
                &format!("unsupported term {term:?}: use state=RUNNING, kind=FORMATION, … joined by ' AND '"),
            )
        };
        let (key, value) = term.split_once('=').ok_or_else(bad)?;
        let value = value.trim().trim_matches('"').to_ascii_uppercase();
        match key.trim() {
            "state" => {
                let s = v1::StudyState::from_str_name(&format!("STUDY_STATE_{value}")).ok_or_else(bad)?;
                out.state = wire::state_from_proto(s as i32, "filter")?;
            }
            "kind" => {
                let k = v1::StudyKind::from_str_name(&format!("STUDY_KIND_{value}")).ok_or_else(bad)?;
                out.kind = wire::kind_from_proto(k as i32, "filter")?;
            }
            _ => return Err(bad()),
        }
    }
    Ok(out)
}

#[tonic::async_trait]
impl StudyService for StudyApi {
    async fn create_study(
        &self,
        request: Request<v1::CreateStudyRequest>,
    ) -> Result<Response<Operation>, Status> {
        let studies = self.studies()?;
        Ok(Response::new(studies.create(request.get_ref()).await?))
    }

    async fn get_study(&self, request: Request<v1::GetStudyRequest>) -> Result<Response<v1::Study>, Status> {
        let id = parse_name(&request.get_ref().name, "studies/", "name")?;
        let study = self.studies()?.study(id).await?;
        Ok(Response::new(wire::study_to_proto(&study)))
    }

    async fn list_studies(
        &self,
        request: Request<v1::ListStudiesRequest>,
    ) -> Result<Response<v1::ListStudiesResponse>, Status> {
        let r = request.get_ref();
        let filter = StudyFilter {
            kind: wire::kind_from_proto(r.kind, "kind")?,
            state: wire::state_from_proto(r.state, "state")?,
            labels: r.labels.clone().into_iter().collect(),
        };
        let page = page(r.page_size, &r.page_token, STUDY_PAGE, "page_size")?;
        let found =
            self.studies()?.store().list_studies(&filter, &page).await.map_err(|e| store_status(&e))?;
        Ok(Response::new(v1::ListStudiesResponse {
            studies: found.items.iter().map(wire::study_to_proto).collect(),
            next_page_token: found.next_token,
        }))
    }

    async fn delete_study(&self, request: Request<v1::DeleteStudyRequest>) -> Result<Response<()>, Status> {
        let id = parse_name(&request.get_ref().name, "studies/", "name")?;
        self.studies()?.delete(id).await?;
        Ok(Response::new(()))
    }

    async fn list_trials(
        &self,
        request: Request<v1::ListTrialsRequest>,
    ) -> Result<Response<v1::ListTrialsResponse>, Status> {
        let r = request.get_ref();
        let id = parse_name(&r.study, "studies/", "study")?;
        let filter = TrialFilter {
            state: wire::trial_state_from_proto(r.state, "state")?,
            min_objective: finite_or_absent(r.min_objective, "min_objective")?,
            max_objective: finite_or_absent(r.max_objective, "max_objective")?,
            scope: r.scope,
            phase_prefix: r.phase_prefix.clone(),
            order: wire::order_from_proto(r.order, "order")?,
        };
        if r.phase_prefix.len() > 64 {
            return Err(invalid("phase_prefix", "is longer than 64 bytes"));
        }
        let page = page(r.page_size, &r.page_token, TRIAL_PAGE, "page_size")?;
        let found =
            self.studies()?.store().list_trials(id, &filter, &page).await.map_err(|e| store_status(&e))?;
        Ok(Response::new(v1::ListTrialsResponse {
            trials: found.page.items.iter().map(wire::trial_to_proto).collect(),
            next_page_token: found.page.next_token,
            total_size: found.total,
        }))
    }

    async fn compare_studies(
        &self,
        request: Request<v1::CompareStudiesRequest>,
    ) -> Result<Response<v1::CompareStudiesResponse>, Status> {
        let r = request.get_ref();
        let a = parse_name(&r.a, "studies/", "a")?;
        let b = parse_name(&r.b, "studies/", "b")?;
        let store = self.studies()?.store();
        let summary = |id: &str| {
            let id = id.to_owned();
            async move {
                let study = store.get_study(&id).await.map_err(|e| store_status(&e))?;
                let best = store.best_trial(&id).await.map_err(|e| store_status(&e))?;
                let convergence =
                    store.convergence(&id, CONVERGENCE_POINTS).await.map_err(|e| store_status(&e))?;
                Ok::<_, Status>((study, best, convergence))
            }
        };
        let (sa, ba, ca) = summary(a).await?;
        let (sb, bb, cb) = summary(b).await?;
        let c = swarmgear_store::compare::compare(ba.as_ref(), bb.as_ref());
        let params =
            c.params.into_iter().map(|(name, a, b)| v1::ParameterComparison { name, a, b }).collect();
        Ok(Response::new(v1::CompareStudiesResponse {
            a: Some(v1::StudySummary {
                study: Some(wire::study_to_proto(&sa)),
                best_trial: ba.as_ref().map(wire::trial_to_proto),
                convergence: wire::convergence_to_proto(&ca),
            }),
            b: Some(v1::StudySummary {
                study: Some(wire::study_to_proto(&sb)),
                best_trial: bb.as_ref().map(wire::trial_to_proto),
                convergence: wire::convergence_to_proto(&cb),
            }),
            params,
            best_objective_delta: c.delta,
            better: c.better.as_str().to_owned(),
        }))
    }
}

#[tonic::async_trait]
impl Operations for StudyApi {
    async fn list_operations(
        &self,
        request: Request<ListOperationsRequest>,
    ) -> Result<Response<ListOperationsResponse>, Status> {
        let r = request.get_ref();
        if !(r.name.is_empty() || r.name == "operations") {
            return Err(invalid("name", "must be empty or \"operations\""));
        }
        let filter = operations_filter(&r.filter)?;
        let page = page(r.page_size, &r.page_token, STUDY_PAGE, "page_size")?;
        let studies = self.studies()?;
        let found = studies.store().list_studies(&filter, &page).await.map_err(|e| store_status(&e))?;
        let mut operations = Vec::with_capacity(found.items.len());
        for s in &found.items {
            operations.push(studies.operation(&s.id).await?);
        }
        Ok(Response::new(ListOperationsResponse { operations, next_page_token: found.next_token }))
    }

    async fn get_operation(
        &self,
        request: Request<GetOperationRequest>,
    ) -> Result<Response<Operation>, Status> {
        let id = parse_name(&request.get_ref().name, "operations/", "name")?;
        Ok(Response::new(self.studies()?.operation(id).await?))
    }

    async fn delete_operation(
        &self,
        request: Request<DeleteOperationRequest>,
    ) -> Result<Response<()>, Status> {
        let id = parse_name(&request.get_ref().name, "operations/", "name")?;
        self.studies()?.delete(id).await?;
        Ok(Response::new(()))
    }

    async fn cancel_operation(
        &self,
        request: Request<CancelOperationRequest>,
    ) -> Result<Response<()>, Status> {
        let id = parse_name(&request.get_ref().name, "operations/", "name")?;
        self.studies()?.cancel(id).await?;
        Ok(Response::new(()))
    }

    async fn wait_operation(
        &self,
        request: Request<WaitOperationRequest>,
    ) -> Result<Response<Operation>, Status> {
        let r = request.get_ref();
        let id = parse_name(&r.name, "operations/", "name")?;
        let timeout = match &r.timeout {
            None => WAIT.0,
            Some(d) if d.seconds < 0 || d.nanos < 0 => {
                return Err(invalid("timeout", "must not be negative"));
            }
            Some(d) => Duration::new(d.seconds as u64, d.nanos as u32).min(WAIT.1),
        };
        Ok(Response::new(self.studies()?.wait(id, timeout).await?))
    }
}
