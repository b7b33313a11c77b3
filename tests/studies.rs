//! Studies over the real server: a study started as an operation ends with exactly the unary
//! call's result and records every evaluation; a retried start is idempotent; `kill -9` in the
//! middle of a tuning and a restart resume it from its checkpoint to exactly the uninterrupted
//! result (SQLite, and PostgreSQL when `SWARMGEAR_TEST_POSTGRES` names a server); a store that
//! cannot be used costs the studies, not the tuning service.

use std::time::{Duration, Instant};

use prost::Message;
use swarmgear_proto::google::longrunning::operations_client::OperationsClient;
use swarmgear_proto::google::longrunning::{
    CancelOperationRequest, DeleteOperationRequest, GetOperationRequest, Operation, WaitOperationRequest,
    operation,
};
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_proto::v1::{self, create_study_request::Spec};
use swarmgear_tests::{
    ServerProcess, client, connect, paper_square, paper_square_simulate, paper_square_tuning, ring_setup,
};
use tonic::Code;
use tonic::transport::Channel;

pub(crate) fn create(spec: v1::TuneFormationRequest, request_id: &str) -> v1::CreateStudyRequest {
    v1::CreateStudyRequest {
        request_id: request_id.into(),
        display_name: "paper-square".into(),
        labels: [("mission".to_owned(), "square".to_owned())].into(),
        spec: Some(Spec::Formation(spec)),
    }
}

pub(crate) fn id_of(op: &Operation) -> &str {
    op.name.strip_prefix("operations/").expect("an operations/ name")
}

pub(crate) async fn wait_done(ops: &mut OperationsClient<Channel>, name: &str) -> Operation {
    let started = Instant::now();
    loop {
        let op = ops
            .wait_operation(WaitOperationRequest {
                name: name.into(),
                timeout: Some(prost_types::Duration { seconds: 5, nanos: 0 }),
            })
            .await
            .expect("wait answers")
            .into_inner();
        if op.done {
            return op;
        }
        assert!(started.elapsed() < Duration::from_secs(300), "{name} did not finish: {op:?}");
    }
}

/// The decoded response of a finished operation, with its wall time zeroed (the only field two
/// runs of the same request and seed may differ in).
pub(crate) fn formation_response(op: &Operation) -> v1::TuneFormationResponse {
    match &op.result {
        Some(operation::Result::Response(any)) => {
            assert_eq!(any.type_url, "type.googleapis.com/swarmgear.v1.TuneFormationResponse");
            let mut r = v1::TuneFormationResponse::decode(any.value.as_slice()).expect("decodes");
            without_time(&mut r);
            r
        }
        other => panic!("expected a response, got {other:?}"),
    }
}

pub(crate) fn without_time(r: &mut v1::TuneFormationResponse) {
    if let Some(run) = r.run.as_mut() {
        run.elapsed_s = 0.0;
    }
}

fn metadata(op: &Operation) -> v1::OperationMetadata {
    let any = op.metadata.as_ref().expect("metadata");
    assert_eq!(any.type_url, "type.googleapis.com/swarmgear.v1.OperationMetadata");
    v1::OperationMetadata::decode(any.value.as_slice()).expect("decodes")
}

#[tokio::test]
async fn a_study_ends_with_the_unary_result_records_every_evaluation_and_a_retry_is_idempotent() {
    let dir = tempfile::tempdir().unwrap();
    let store = format!("sqlite://{}", dir.path().join("studies.db").display());
    let server = ServerProcess::start(&["--store", &store]).expect("server starts");
    let channel = connect(&server).await;
    let (mut studies, mut ops) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    let request = paper_square_tuning(40, 7);

    let op = studies.create_study(create(request.clone(), "retry-me")).await.expect("starts").into_inner();
    let again = studies.create_study(create(request.clone(), "retry-me")).await.expect("starts").into_inner();
    assert_eq!(again.name, op.name, "a retried start returns the same operation");
    let done = wait_done(&mut ops, &op.name).await;
    let from_study = formation_response(&done);

    let unary = client(&server).await.tune_formation(request).await.expect("unary answers");
    let recorded_as =
        unary.metadata().get("x-swarmgear-study").expect("names its study").to_str().unwrap().to_owned();
    let mut unary = unary.into_inner();
    without_time(&mut unary);
    assert_eq!(from_study, unary, "the operation's result is the unary call's");

    let id = id_of(&op).to_owned();
    let study =
        studies.get_study(v1::GetStudyRequest { name: format!("studies/{id}") }).await.unwrap().into_inner();
    assert_eq!(study.state(), v1::StudyState::Succeeded);
    assert_eq!(study.kind(), v1::StudyKind::Formation);
    assert_eq!(study.labels.get("mission").map(String::as_str), Some("square"));
    let run = from_study.run.as_ref().expect("run info");
    let reference = from_study.reference.as_ref().map_or(0, |r| r.evaluations);
    assert_eq!(study.evaluations, run.evaluations + reference, "one trial per evaluation");
    let meta = metadata(&done);
    assert_eq!(meta.evaluations_done, study.evaluations);

    // Every trial, paged; the best one is the study's best objective.
    let mut trials = Vec::new();
    let mut token = String::new();
    loop {
        let page = studies
            .list_trials(v1::ListTrialsRequest {
                study: study.name.clone(),
                page_size: 7,
                page_token: token.clone(),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(page.total_size, study.evaluations);
        trials.extend(page.trials);
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    let ids: Vec<u64> = trials.iter().map(|t| t.id).collect();
    assert_eq!(ids, (1..=study.evaluations).collect::<Vec<_>>());
    let best = trials.iter().map(|t| t.objective).fold(f64::INFINITY, f64::min);
    assert_eq!(study.best_objective, Some(best));
    let by_objective = studies
        .list_trials(v1::ListTrialsRequest {
            study: study.name.clone(),
            page_size: 1,
            order: v1::TrialOrder::Objective as i32,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(by_objective.trials[0].objective, best);

    // The unary call's study, compared with the operation's: the same search, a tie.
    let compared = studies
        .compare_studies(v1::CompareStudiesRequest { a: study.name.clone(), b: recorded_as.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(compared.better, "tie");
    assert_eq!(compared.best_objective_delta, Some(0.0));
    assert!(compared.params.iter().all(|p| p.a == p.b && p.a.is_some()), "{:?}", compared.params);
    let convergence = &compared.a.as_ref().unwrap().convergence;
    assert!(
        convergence
            .windows(2)
            .all(|w| w[1].best_objective < w[0].best_objective && w[1].evaluation > w[0].evaluation)
    );
    assert_eq!(convergence.last().map(|p| p.best_objective), Some(best));

    let listed = studies
        .list_studies(v1::ListStudiesRequest {
            labels: [("mission".to_owned(), "square".to_owned())].into(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(listed.studies.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), [study.name.as_str()]);

    // Deleting: the study and its trials go; the name is then NOT_FOUND.
    ops.delete_operation(DeleteOperationRequest { name: op.name.clone() }).await.expect("deleted");
    let gone = studies.get_study(v1::GetStudyRequest { name: study.name.clone() }).await.expect_err("gone");
    assert_eq!(gone.code(), Code::NotFound);
}

/// A tuning long enough to interrupt: a particle swarm over paper-square with a ring of twelve
/// followers (the general simulation path; a star's candidate lanes would end it too soon).
fn long_tuning(evaluations: u32, seed: u64) -> v1::TuneFormationRequest {
    v1::TuneFormationRequest {
        leader: Some(paper_square()),
        swarm: Some(ring_setup(12)),
        tuning: Some(v1::FormationTuning {
            budget: Some(v1::Budget {
                evaluations: Some(evaluations),
                starts: Some(2),
                solver: v1::Solver::ParticleSwarm as i32,
            }),
            reference_evaluations: Some(0),
            ..Default::default()
        }),
        seed,
        schedule: None,
    }
}

/// Starts a long study, kills the server with SIGKILL once a checkpoint is committed, restarts
/// it on the same store and checks the study resumes and ends with the uninterrupted result.
async fn kill_9_and_resume(store: &str) {
    let request = long_tuning(3000, 3);
    let server = ServerProcess::start(&["--store", store]).expect("server starts");
    let channel = connect(&server).await;
    let (mut studies, ops) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    let op = studies.create_study(create(request.clone(), "")).await.expect("starts").into_inner();
    let id = id_of(&op).to_owned();
    let name = format!("studies/{id}");
    let committed = loop {
        let study = studies.get_study(v1::GetStudyRequest { name: name.clone() }).await.unwrap().into_inner();
        assert_ne!(
            study.state(),
            v1::StudyState::Succeeded,
            "the tuning finished before it could be interrupted"
        );
        if study.evaluations >= 300 {
            break study.evaluations;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    server.kill_9().expect("killed");
    let killed = Instant::now();

    let server = ServerProcess::start(&["--store", store]).expect("server restarts");
    let channel = connect(&server).await;
    let (mut studies, mut ops2) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    // Progress past the checkpoint, from the resumed run.
    loop {
        let op =
            ops2.get_operation(GetOperationRequest { name: op.name.clone() }).await.unwrap().into_inner();
        let meta = metadata(&op);
        if op.done || meta.evaluations_done > committed {
            assert_eq!(meta.resumed, 1, "{meta:?}");
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    println!(
        "kill -9 to resumed progress past the checkpoint of {committed} trials: {:.3} s",
        killed.elapsed().as_secs_f64()
    );
    let resumed = formation_response(&wait_done(&mut ops2, &op.name).await);
    let study = studies.get_study(v1::GetStudyRequest { name: name.clone() }).await.unwrap().into_inner();
    assert_eq!(study.resumed, 1);
    let run = resumed.run.as_ref().expect("run info");
    assert_eq!(study.evaluations, run.evaluations, "the resumed study's log holds each evaluation once");

    let mut uninterrupted = client(&server).await.tune_formation(request).await.expect("unary").into_inner();
    without_time(&mut uninterrupted);
    assert_eq!(resumed, uninterrupted, "the resumed study ends exactly like an uninterrupted run");
    drop(ops);
}

#[tokio::test]
async fn kill_9_in_the_middle_of_a_tuning_resumes_to_the_uninterrupted_result_on_sqlite() {
    let dir = tempfile::tempdir().unwrap();
    kill_9_and_resume(&format!("sqlite://{}", dir.path().join("studies.db").display())).await;
}

/// A fresh database on the PostgreSQL test server, or `None` (after saying so) without one.
pub(crate) async fn postgres_database() -> Option<String> {
    let server = match std::env::var("SWARMGEAR_TEST_POSTGRES") {
        Ok(url) if !url.is_empty() => url,
        _ if std::env::var_os("CI").is_some() => {
            panic!("PostgreSQL is required in CI: set SWARMGEAR_TEST_POSTGRES")
        }
        _ => {
            println!(
                "PostgreSQL test skipped: SWARMGEAR_TEST_POSTGRES is not set (scripts/postgres.sh start)"
            );
            return None;
        }
    };
    let name = format!("it_{}_{}", std::process::id(), uuid_like());
    let admin = sqlx::PgPool::connect(&server).await.expect("the PostgreSQL test server answers");
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&admin)
        .await
        .expect("created");
    admin.close().await;
    let (base, _) = server.rsplit_once('/').expect("a URL with a database");
    Some(format!("{base}/{name}"))
}

fn uuid_like() -> u128 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() % 1_000_000_000_000
}

/// Held by the PostgreSQL tests here; the one that stops the server holds it alone.
pub(crate) static PG: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[tokio::test]
async fn kill_9_in_the_middle_of_a_tuning_resumes_to_the_uninterrupted_result_on_postgres() {
    let _pg = PG.lock().await;
    if let Some(url) = postgres_database().await {
        kill_9_and_resume(&url).await;
    }
}

/// Runs `scripts/postgres.sh ACTION`: its printed line, or its complaint.
pub(crate) fn try_postgres_script(action: &str) -> Result<String, String> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/postgres.sh");
    let out =
        std::process::Command::new("bash").arg(script).arg(action).output().map_err(|e| e.to_string())?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_owned())
    } else {
        Err(format!("postgres.sh {action}: {}", String::from_utf8_lossy(&out.stderr)))
    }
}

/// Whether the test PostgreSQL is the one `scripts/postgres.sh` started, so a test may stop and
/// start it (CI always runs that one; elsewhere the restart tests say they are skipped).
pub(crate) fn restartable_postgres() -> bool {
    let scripted = try_postgres_script("url").unwrap_or_default();
    if Some(scripted.as_str()) == std::env::var("SWARMGEAR_TEST_POSTGRES").ok().as_deref() {
        return true;
    }
    assert!(std::env::var_os("CI").is_none(), "CI runs PostgreSQL from scripts/postgres.sh");
    println!("PostgreSQL restart test skipped: SWARMGEAR_TEST_POSTGRES is not scripts/postgres.sh's server");
    false
}

/// Runs `scripts/postgres.sh ACTION`, which must succeed.
pub(crate) fn postgres_script(action: &str) -> String {
    try_postgres_script(action).unwrap_or_else(|e| panic!("{e}"))
}

#[tokio::test]
async fn postgres_going_away_mid_study_loses_no_trial_and_the_study_ends_as_if_it_had_not() {
    let _pg = PG.lock().await;
    let Some(url) = postgres_database().await else { return };
    if !restartable_postgres() {
        return;
    }
    let request = long_tuning(3000, 5);
    let server = ServerProcess::start(&["--store", &url]).expect("server starts");
    let channel = connect(&server).await;
    let (mut studies, mut ops) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    let op = studies.create_study(create(request.clone(), "")).await.expect("starts").into_inner();
    let name = format!("studies/{}", id_of(&op));
    loop {
        let study = studies.get_study(v1::GetStudyRequest { name: name.clone() }).await.unwrap().into_inner();
        assert_ne!(
            study.state(),
            v1::StudyState::Succeeded,
            "the tuning finished before the store went away"
        );
        if study.evaluations >= 200 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    postgres_script("pause");
    let away = studies.get_study(v1::GetStudyRequest { name: name.clone() }).await;
    let unavailable = away.as_ref().err().map(tonic::Status::code);
    // Non-storage calls go on meanwhile, and so does the tuning (its trials wait in memory).
    let simulated = client(&server).await.simulate(paper_square_simulate(1)).await.map(|_| ());
    tokio::time::sleep(Duration::from_millis(500)).await;
    postgres_script("resume");
    assert_eq!(unavailable, Some(Code::Unavailable), "{away:?}");
    simulated.expect("Simulate answers while the store is away");

    let resumed = formation_response(&wait_done(&mut ops, &op.name).await);
    let study = studies.get_study(v1::GetStudyRequest { name: name.clone() }).await.unwrap().into_inner();
    let run = resumed.run.as_ref().expect("run info");
    assert_eq!(study.evaluations, run.evaluations, "every evaluation recorded once");
    let page = studies
        .list_trials(v1::ListTrialsRequest { study: name.clone(), page_size: 10_000, ..Default::default() })
        .await
        .unwrap()
        .into_inner();
    let ids: Vec<u64> = page.trials.iter().map(|t| t.id).collect();
    assert_eq!(ids, (1..=study.evaluations).collect::<Vec<_>>(), "no gap, no duplicate");
    let mut uninterrupted = client(&server).await.tune_formation(request).await.expect("unary").into_inner();
    without_time(&mut uninterrupted);
    assert_eq!(resumed, uninterrupted);
}

#[tokio::test]
async fn a_cancelled_study_ends_cancelled_and_can_then_be_deleted() {
    let server = ServerProcess::start(&[]).expect("server starts with its default store");
    let channel = connect(&server).await;
    let (mut studies, mut ops) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    let op = studies.create_study(create(long_tuning(20_000, 1), "")).await.expect("starts").into_inner();
    let refused =
        ops.delete_operation(DeleteOperationRequest { name: op.name.clone() }).await.expect_err("running");
    assert_eq!(refused.code(), Code::FailedPrecondition, "{refused:?}");
    ops.cancel_operation(CancelOperationRequest { name: op.name.clone() }).await.expect("cancel answers");
    let done = wait_done(&mut ops, &op.name).await;
    match &done.result {
        Some(operation::Result::Error(e)) => assert_eq!(e.code, Code::Cancelled as i32, "{e:?}"),
        other => panic!("expected a cancellation, got {other:?}"),
    }
    assert_eq!(metadata(&done).state(), v1::StudyState::Cancelled);
    ops.delete_operation(DeleteOperationRequest { name: op.name.clone() }).await.expect("deleted once ended");
    let unknown = ops.get_operation(GetOperationRequest { name: op.name.clone() }).await.expect_err("gone");
    assert_eq!(unknown.code(), Code::NotFound);
    let bad =
        ops.get_operation(GetOperationRequest { name: "studies/x".into() }).await.expect_err("bad name");
    assert_eq!(bad.code(), Code::InvalidArgument);
}

#[tokio::test]
async fn an_unusable_store_costs_the_studies_not_the_tuning_service() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("studies.db");
    std::fs::write(&path, b"this is not a database, it is a text file that got in the way").unwrap();
    let server =
        ServerProcess::start(&["--store", &format!("sqlite://{}", path.display())]).expect("server starts");
    let channel = connect(&server).await;
    let status = StudyServiceClient::new(channel.clone())
        .create_study(create(paper_square_tuning(20, 1), ""))
        .await
        .expect_err("no store");
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(status.message().contains("studies.db"), "names the file: {}", status.message());
    // Non-storage calls go on, and a tuning still answers (unrecorded).
    client(&server).await.simulate(paper_square_simulate(1)).await.expect("simulate answers");
    let reply =
        client(&server).await.tune_formation(paper_square_tuning(20, 1)).await.expect("tuning answers");
    assert!(reply.metadata().get("x-swarmgear-study").is_none());

    let none = ServerProcess::start(&["--no-store"]).expect("server starts");
    let status = OperationsClient::new(connect(&none).await)
        .get_operation(GetOperationRequest { name: "operations/abc".into() })
        .await
        .expect_err("no store");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(status.message().contains("--store"), "{}", status.message());
}
