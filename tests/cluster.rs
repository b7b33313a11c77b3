//! Scale-out over the real thing: three `swarmgear-server --workers 1` replicas on loopback
//! ports share the studies of one PostgreSQL database (the one `.ci/run` starts). A 24-candidate
//! sweep split across them, with a replica joining late and another killed (`kill -9`) in the
//! middle, ends exactly like the same sweep run in one process and loses no unit; a cancel sent
//! to one replica stops the units running on the others.

use std::time::{Duration, Instant};

use swarmgear_proto::google::longrunning::operations_client::OperationsClient;
use swarmgear_proto::google::longrunning::{CancelOperationRequest, GetOperationRequest};
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_proto::v1::{self};
use swarmgear_tests::{ServerProcess, client, connect};

use crate::studies::{
    PG, create, formation_response, id_of, postgres_database, postgres_script, restartable_postgres,
    wait_done, without_time,
};

/// Lease of the test replicas, s: short, so a killed replica's units come back quickly.
const LEASE_S: &str = "2";

/// A sweep of `graphs` link graphs and the APF on paper-square, `evaluations` per candidate.
fn sweep(graphs: usize, evaluations: u32, seed: u64) -> v1::TuneFormationRequest {
    swarmgear_tests::paper_square_sweep(graphs, evaluations, seed)
}

fn replica(store: &str) -> ServerProcess {
    ServerProcess::start(&["--store", store, "--workers", "1", "--lease-s", LEASE_S]).expect("replica starts")
}

/// One unit as the database has it: (index, state, owner, claims, done_ms).
type UnitRow = (i32, String, Option<String>, i32, Option<i64>);

async fn units(db: &sqlx::PgPool, study: &str) -> Vec<UnitRow> {
    sqlx::query_as(
        "SELECT idx, state, owner, claims, done_ms FROM study_units WHERE study_id = $1 ORDER BY idx",
    )
    .bind(study)
    .fetch_all(db)
    .await
    .expect("units readable")
}

fn ran_on(row: &UnitRow, replica: u32) -> bool {
    row.2.as_deref().is_some_and(|o| o.ends_with(&format!("@pid{replica}")))
}

/// Polls the study's units until `done` holds (at most two minutes).
async fn until(
    db: &sqlx::PgPool,
    study: &str,
    what: &str,
    done: impl Fn(&[UnitRow]) -> bool,
) -> Vec<UnitRow> {
    let started = Instant::now();
    loop {
        let rows = units(db, study).await;
        if done(&rows) {
            return rows;
        }
        assert!(started.elapsed() < Duration::from_secs(120), "waited two minutes for {what}: {rows:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Freezes the replica `pid` (SIGSTOP) at a moment it holds units, and returns them: the
/// pending units it claimed last. Frozen, it changes nothing, so the set is exact; a freeze that
/// catches it between units is undone (SIGCONT) and tried again.
async fn freeze_holding(db: &sqlx::PgPool, study: &str, pid: u32) -> Vec<usize> {
    loop {
        until(db, study, "a unit held by the replica", |rows| {
            rows.iter().any(|r| r.1 == "pending" && ran_on(r, pid))
        })
        .await;
        signal(pid, "STOP");
        let held: Vec<usize> = units(db, study)
            .await
            .iter()
            .filter(|r| r.1 == "pending" && ran_on(r, pid))
            .map(|r| r.0 as usize)
            .collect();
        if !held.is_empty() {
            return held;
        }
        signal(pid, "CONT");
    }
}

#[tokio::test]
async fn a_sweep_split_across_three_replicas_with_one_killed_ends_exactly_as_in_one_process() {
    let _pg = PG.lock().await;
    let Some(store) = postgres_database().await else { return };
    let db = sqlx::PgPool::connect(&store).await.expect("test database");
    let a = replica(&store);
    let b = replica(&store);
    let (a_pid, b_pid) = (a.pid(), b.pid());
    let request = sweep(23, 30, 11);
    let channel = connect(&a).await;
    let (mut studies, _) = (StudyServiceClient::new(channel.clone()), OperationsClient::new(channel));
    let op =
        studies.create_study(create(request.clone(), "cluster-sweep")).await.expect("starts").into_inner();
    let id = id_of(&op).to_owned();
    until(&db, &id, "the first units", |rows| {
        rows.len() == 24 && rows.iter().filter(|r| r.1 == "succeeded").count() >= 2
    })
    .await;

    // A replica started now joins and takes work.
    let c = replica(&store);
    // Kill B while it holds a unit (frozen first, so the units it held are known exactly).
    let held = freeze_holding(&db, &id, b_pid).await;
    let b_endpoint = b.endpoint();
    b.kill_9().expect("killed");

    // Any replica answers for the study: wait on C, which did not start it.
    let mut ops = OperationsClient::new(connect(&c).await);
    let done = wait_done(&mut ops, &op.name).await;
    let distributed = formation_response(&done);
    let rows = units(&db, &id).await;
    assert_eq!(rows.len(), 24);
    assert!(rows.iter().all(|r| r.1 == "succeeded"), "no unit lost or failed: {rows:?}");
    for &i in &held {
        let rerun = &rows[i];
        assert!(
            rerun.3 >= 2 && !ran_on(rerun, b_pid),
            "the killed replica's unit ran again elsewhere: {rerun:?}"
        );
    }
    assert!(rows.iter().any(|r| ran_on(r, c.pid())), "the late replica took work: {rows:?}");
    assert!(rows.iter().any(|r| ran_on(r, a_pid)), "the first replica took work: {rows:?}");
    assert_eq!(distributed.candidates.len(), 24);

    // The same sweep in one process (A's unary call runs it in-process).
    let mut in_process = client(&a).await.tune_formation(request).await.expect("unary").into_inner();
    without_time(&mut in_process);
    assert_eq!(distributed, in_process, "the split sweep is the one-process sweep, bit for bit");
    let study =
        studies.get_study(v1::GetStudyRequest { name: format!("studies/{id}") }).await.unwrap().into_inner();
    assert_eq!(study.state(), v1::StudyState::Succeeded);
    // B's interrupted unit may have committed some trials twice (before and after the kill,
    // when its replay had not seen them yet); every evaluation is in the log at least once.
    let run = distributed.run.as_ref().expect("run info");
    assert!(
        study.evaluations >= run.evaluations,
        "{} trials < {} evaluations",
        study.evaluations,
        run.evaluations
    );

    // The CLI balanced over the replicas, the killed one first in the list, sees one service.
    let servers = format!("{b_endpoint},{},{}", a.endpoint(), c.endpoint());
    for _ in 0..3 {
        let out = std::process::Command::new(swarmgear_tests::swarmgear_binary().expect("the CLI builds"))
            .args(["--server", &servers, "--json", "studies", "show", &id])
            .output()
            .expect("runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout} {}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains(&id) && stdout.to_lowercase().contains("succeeded"), "{stdout}");
    }
}

#[tokio::test]
async fn a_cancel_sent_to_one_replica_stops_the_units_running_on_the_others() {
    let _pg = PG.lock().await;
    let Some(store) = postgres_database().await else { return };
    let db = sqlx::PgPool::connect(&store).await.expect("test database");
    let a = replica(&store);
    let b = replica(&store);
    // Two candidates far too long to end by themselves during the test (2500 starts each).
    let mut request = sweep(1, 45_000, 5);
    if let Some(budget) = request.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        budget.starts = Some(2500);
    }
    let mut studies = StudyServiceClient::new(connect(&a).await);
    let op = studies.create_study(create(request, "cluster-cancel")).await.expect("starts").into_inner();
    let id = id_of(&op).to_owned();
    let rows = until(&db, &id, "a unit running on each replica", |rows| {
        let running = |r: &ServerProcess| rows.iter().any(|row| row.1 == "pending" && ran_on(row, r.pid()));
        running(&a) && running(&b)
    })
    .await;
    let in_flight: Vec<i32> =
        rows.iter().filter(|r| r.1 == "pending" && r.2.is_some()).map(|r| r.0).collect();
    let mut ops = OperationsClient::new(connect(&b).await);
    ops.cancel_operation(CancelOperationRequest { name: op.name.clone() }).await.expect("cancel answers");
    let cancelled_at = Instant::now();
    let done = wait_done(&mut ops, &op.name).await;
    println!(
        "cancel to study done across two replicas: {:.2} s (lease {LEASE_S} s)",
        cancelled_at.elapsed().as_secs_f64()
    );
    let op_now = ops.get_operation(GetOperationRequest { name: op.name.clone() }).await.unwrap().into_inner();
    assert!(op_now.done);
    match &done.result {
        Some(swarmgear_proto::google::longrunning::operation::Result::Error(e)) => {
            assert_eq!(e.code, tonic::Code::Cancelled as i32, "{e:?}");
        }
        other => panic!("expected a cancellation, got {other:?}"),
    }
    let rows = units(&db, &id).await;
    assert!(rows.iter().all(|r| r.1 != "pending"), "every unit ended: {rows:?}");
    for i in in_flight {
        assert_eq!(rows[i as usize].1, "cancelled", "unit {i}, running when cancelled, stopped: {rows:?}");
    }
    assert!(rows.iter().all(|r| r.1 == "cancelled"), "no unit ran to its end: {rows:?}");
}

#[tokio::test]
async fn postgres_restarting_under_two_replicas_delays_a_sweep_and_changes_nothing() {
    let _pg = PG.lock().await;
    let Some(store) = postgres_database().await else { return };
    if !restartable_postgres() {
        return;
    }
    let a = replica(&store);
    let b = replica(&store);
    let request = sweep(11, 60, 13);
    let mut studies = StudyServiceClient::new(connect(&a).await);
    let op =
        studies.create_study(create(request.clone(), "cluster-restart")).await.expect("starts").into_inner();
    let id = id_of(&op).to_owned();
    {
        let db = sqlx::PgPool::connect(&store).await.expect("test database");
        until(&db, &id, "the first unit", |rows| rows.iter().any(|r| r.1 == "succeeded")).await;
        db.close().await;
    }
    postgres_script("restart");
    let mut ops = OperationsClient::new(connect(&b).await);
    let done = wait_done(&mut ops, &op.name).await;
    let distributed = formation_response(&done);
    let db = sqlx::PgPool::connect(&store).await.expect("test database");
    let rows = units(&db, &id).await;
    assert!(rows.len() == 12 && rows.iter().all(|r| r.1 == "succeeded"), "{rows:?}");
    let mut in_process = client(&a).await.tune_formation(request).await.expect("unary").into_inner();
    without_time(&mut in_process);
    assert_eq!(distributed, in_process, "the sweep ends as if the store had not gone away");
}

/// Sends `signal` (`STOP`, `CONT`) to `pid`.
fn signal(pid: u32, signal: &str) {
    let ok = std::process::Command::new("kill").args([&format!("-{signal}"), &pid.to_string()]).status();
    assert!(ok.is_ok_and(|s| s.success()), "kill -{signal} {pid}");
}

#[tokio::test]
async fn a_frozen_replica_that_comes_back_cannot_overwrite_the_unit_it_lost() {
    let _pg = PG.lock().await;
    let Some(store) = postgres_database().await else { return };
    let db = sqlx::PgPool::connect(&store).await.expect("test database");
    let a = replica(&store);
    let (b, b_log) = ServerProcess::start_capturing(
        "127.0.0.1:0",
        &["--store", &store, "--workers", "1", "--lease-s", LEASE_S],
    )
    .expect("replica starts");
    // Candidates of a few seconds each, so B is caught in the middle of one.
    let mut request = sweep(3, 12_000, 17);
    if let Some(budget) = request.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        budget.starts = Some(600);
    }
    let mut studies = StudyServiceClient::new(connect(&a).await);
    let op =
        studies.create_study(create(request.clone(), "cluster-zombie")).await.expect("starts").into_inner();
    let id = id_of(&op).to_owned();
    let b_pid = b.pid();
    // B freezes (as a replica cut off or stalled would): no heartbeat, its attempt suspended.
    let held = freeze_holding(&db, &id, b_pid).await[0];
    let a_pid = a.pid();
    until(&db, &id, "A to run the frozen replica's unit to its end", |rows| {
        rows[held].1 == "succeeded" && ran_on(&rows[held], a_pid)
    })
    .await;
    // B wakes up and finishes its stale attempt: its outcome is refused.
    signal(b_pid, "CONT");
    let mut ops = OperationsClient::new(connect(&a).await);
    let distributed = formation_response(&wait_done(&mut ops, &op.name).await);
    let fenced = (0..600).any(|_| {
        let line = b_log.recv_timeout(Duration::from_millis(100)).unwrap_or_default();
        line.contains("a newer attempt holds its claim")
    });
    let rows = units(&db, &id).await;
    assert!(ran_on(&rows[held], a_pid) && rows[held].3 >= 2, "the unit stays A's: {:?}", rows[held]);
    assert!(fenced, "B's stale outcome was refused (fenced)");
    let mut in_process = client(&a).await.tune_formation(request).await.expect("unary").into_inner();
    without_time(&mut in_process);
    assert_eq!(distributed, in_process);
    drop(b);
}
