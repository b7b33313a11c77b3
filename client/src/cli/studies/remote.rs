//! `studies` with `--server URL`: the server's `swarmgear.v1.StudyService`, its messages read
//! back into the store's records. A study the server does not know is "no study ID" (exit 2);
//! other statuses go through the remote mode's `status_error`.

use swarmgear_proto::v1;
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_store::{
    ConvergencePoint, NewTrial, Page, PageRequest, Study, StudyError, StudyFilter, StudyKind, StudyState,
    Trial, TrialPage, TrialState,
};
use tonic::transport::Channel;

use super::super::CliError;
use super::super::remote::status_error;
use super::Summary;

/// A connected StudyService client with its bearer token.
#[derive(Debug)]
pub(super) struct Client {
    inner: StudyServiceClient<Channel>,
    url: String,
    token: Option<String>,
}

fn name(id: &str) -> String {
    format!("studies/{id}")
}

impl Client {
    pub(super) async fn connect(url: &str, token: Option<&str>) -> Result<Self, CliError> {
        let channel = crate::cli::channel::connect(url).await?;
        Ok(Self {
            inner: StudyServiceClient::new(channel),
            url: url.to_owned(),
            token: token.map(str::to_owned),
        })
    }

    fn request<T>(&self, message: T) -> Result<tonic::Request<T>, CliError> {
        let mut req = tonic::Request::new(message);
        if let Some(t) = &self.token {
            let value = format!("Bearer {t}")
                .parse()
                .map_err(|_| CliError::Usage("--token: not a valid header value".into()))?;
            req.metadata_mut().insert("authorization", value);
        }
        Ok(req)
    }

    fn bad_reply(&self, what: &str) -> CliError {
        CliError::Model {
            context: format!("the reply of {}", self.url),
            message: what.to_owned(),
            bad_input: false,
        }
    }

    pub(super) async fn get(&mut self, id: &str) -> Result<Study, CliError> {
        let req = self.request(v1::GetStudyRequest { name: name(id) })?;
        let s = self.inner.get_study(req).await.map_err(|s| status(id, &s))?.into_inner();
        self.study(&s)
    }

    pub(super) async fn list(
        &mut self,
        filter: &StudyFilter,
        page: &PageRequest,
    ) -> Result<Page<Study>, CliError> {
        let req = self.request(v1::ListStudiesRequest {
            page_size: i32::try_from(page.size).unwrap_or(i32::MAX),
            page_token: page.token.clone(),
            kind: filter.kind.map_or(v1::StudyKind::Unspecified, kind_to_proto) as i32,
            state: filter.state.map_or(v1::StudyState::Unspecified, state_to_proto) as i32,
            labels: filter.labels.clone().into_iter().collect(),
        })?;
        let r = self.inner.list_studies(req).await.map_err(|s| status_error(&s))?.into_inner();
        let items = r.studies.iter().map(|s| self.study(s)).collect::<Result<_, _>>()?;
        Ok(Page { items, next_token: r.next_page_token })
    }

    pub(super) async fn trials(&mut self, id: &str, page: &PageRequest) -> Result<TrialPage, CliError> {
        let req = self.request(v1::ListTrialsRequest {
            study: name(id),
            page_size: i32::try_from(page.size).unwrap_or(i32::MAX),
            page_token: page.token.clone(),
            ..Default::default()
        })?;
        let r = self.inner.list_trials(req).await.map_err(|s| status(id, &s))?.into_inner();
        let items = r.trials.iter().map(trial).collect();
        Ok(TrialPage { page: Page { items, next_token: r.next_page_token }, total: r.total_size })
    }

    /// The study, its best trial and its convergence: the server's `CompareStudies` of the
    /// study with itself, the one call that answers all three.
    pub(super) async fn summary(&mut self, id: &str) -> Result<Summary, CliError> {
        let req = self.request(v1::CompareStudiesRequest { a: name(id), b: name(id) })?;
        let r = self.inner.compare_studies(req).await.map_err(|s| status(id, &s))?.into_inner();
        let a = r.a.ok_or_else(|| self.bad_reply("CompareStudies without a summary"))?;
        let study = a.study.as_ref().ok_or_else(|| self.bad_reply("a summary without its study"))?;
        Ok(Summary {
            study: self.study(study)?,
            best: a.best_trial.as_ref().map(trial),
            convergence: a
                .convergence
                .iter()
                .map(|p| ConvergencePoint { evaluation: p.evaluation, best_objective: p.best_objective })
                .collect(),
        })
    }

    pub(super) async fn delete(&mut self, id: &str) -> Result<(), CliError> {
        let req = self.request(v1::DeleteStudyRequest { name: name(id) })?;
        match self.inner.delete_study(req).await {
            Ok(_) => Ok(()),
            // It started running again between our look and the delete: still bad input.
            Err(s) if s.code() == tonic::Code::FailedPrecondition => {
                Err(CliError::Usage(s.message().to_owned()))
            }
            Err(s) => Err(status(id, &s)),
        }
    }

    fn study(&self, s: &v1::Study) -> Result<Study, CliError> {
        let id =
            s.name.strip_prefix("studies/").ok_or_else(|| self.bad_reply("a study name without studies/"))?;
        let kind = match v1::StudyKind::try_from(s.kind) {
            Ok(v1::StudyKind::Formation) => StudyKind::Formation,
            Ok(v1::StudyKind::Sweep) => StudyKind::Sweep,
            Ok(v1::StudyKind::Gait) => StudyKind::Gait,
            Ok(v1::StudyKind::Mission) => StudyKind::Mission,
            Ok(v1::StudyKind::Calibration) => StudyKind::Calibration,
            _ => return Err(self.bad_reply(&format!("study kind {}", s.kind))),
        };
        let state = match v1::StudyState::try_from(s.state) {
            Ok(v1::StudyState::Queued) => StudyState::Queued,
            Ok(v1::StudyState::Running) => StudyState::Running,
            Ok(v1::StudyState::Succeeded) => StudyState::Succeeded,
            Ok(v1::StudyState::Failed) => StudyState::Failed,
            Ok(v1::StudyState::Cancelled) => StudyState::Cancelled,
            _ => return Err(self.bad_reply(&format!("study state {}", s.state))),
        };
        Ok(Study {
            id: id.to_owned(),
            request_id: String::new(),
            display_name: s.display_name.clone(),
            kind,
            labels: s.labels.clone().into_iter().collect(),
            state,
            seed: s.seed,
            stage: s.stage.clone(),
            // The wire's Study does not carry the budget (the operation's metadata does).
            budget: 0,
            evaluations: s.evaluations,
            best_objective: s.best_objective,
            resumed: s.resumed,
            cancel_requested: false,
            created_ms: ms(s.create_time.as_ref()),
            updated_ms: ms(s.update_time.as_ref()),
            error: s.error.as_ref().map(|e| StudyError { code: e.code, message: e.message.clone() }),
        })
    }
}

/// A status about study `id`: NOT_FOUND is "no study ID" (bad input).
fn status(id: &str, s: &tonic::Status) -> CliError {
    if s.code() == tonic::Code::NotFound {
        CliError::Usage(format!("no study {id}"))
    } else {
        status_error(s)
    }
}

fn ms(t: Option<&prost_types::Timestamp>) -> i64 {
    t.map_or(0, |t| t.seconds.saturating_mul(1000).saturating_add(i64::from(t.nanos / 1_000_000)))
}

fn trial(t: &v1::Trial) -> Trial {
    let named = |v: &[v1::NamedValue]| v.iter().map(|n| (n.name.clone(), n.value)).collect();
    Trial {
        id: t.id,
        trial: NewTrial {
            scope: t.scope,
            phase: t.phase.clone(),
            params: named(&t.params),
            objective: t.objective,
            terms: named(&t.terms),
            state: if t.state == v1::TrialState::Failed as i32 {
                TrialState::Failed
            } else {
                TrialState::Complete
            },
        },
        created_ms: ms(t.create_time.as_ref()),
    }
}

fn kind_to_proto(k: StudyKind) -> v1::StudyKind {
    match k {
        StudyKind::Formation => v1::StudyKind::Formation,
        StudyKind::Sweep => v1::StudyKind::Sweep,
        StudyKind::Gait => v1::StudyKind::Gait,
        StudyKind::Mission => v1::StudyKind::Mission,
        StudyKind::Calibration => v1::StudyKind::Calibration,
    }
}

fn state_to_proto(s: StudyState) -> v1::StudyState {
    match s {
        StudyState::Queued => v1::StudyState::Queued,
        StudyState::Running => v1::StudyState::Running,
        StudyState::Succeeded => v1::StudyState::Succeeded,
        StudyState::Failed => v1::StudyState::Failed,
        StudyState::Cancelled => v1::StudyState::Cancelled,
    }
}
