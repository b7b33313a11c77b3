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
use swarmgear_tests::{ServerProcess, client, paper_square_tuning};

use crate::studies::{
    PG, connect, create, formation_response, id_of, postgres_database, postgres_script, try_postgres_script,
    wait_done, without_time,
};

/// Lease of the test replicas, s: short, so a killed replica's units come back quickly.
const LEASE_S: &str = "2";

/// Every connected graph over the leader and three followers (nodes 0..=3), by edge subset.
fn connected_graphs() -> Vec<Vec<(u32, u32)>> {
    let all = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let mut graphs = Vec::new();
    for mask in 1u32..(1 << all.len()) {
        let edges: Vec<(u32, u32)> =
            all.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, e)| *e).collect();
        let mut reached = vec![0u32];
        while let Some(extra) =
            edges.iter().find_map(|&(a, b)| match (reached.contains(&a), reached.contains(&b)) {
                (true, false) => Some(b),
                (false, true) => Some(a),
                _ => None,
            })
        {
            reached.push(extra);
        }
        if reached.len() == 4 {
            graphs.push(edges);
        }
    }
    graphs
}

/// A sweep of `graphs` link graphs and the APF on paper-square, `evaluations` per candidate.
fn sweep(graphs: usize, evaluations: u32, seed: u64) -> v1::TuneFormationRequest {
    let mut request = paper_square_tuning(evaluations, seed);
    let topologies = connected_graphs()
        .into_iter()
        .take(graphs)
        .map(|edges| v1::Topology {
            kind: Some(v1::topology::Kind::Edges(v1::EdgeList {
                followers: 3,
                edges: edges.into_iter().map(|(a, b)| v1::Edge { a, b }).collect(),
            })),
        })
        .collect();
    if let Some(t) = request.tuning.as_mut() {
        t.sweep = Some(v1::FormationSweep {
            topologies,
            controllers: vec![v1::ControllerKind::Impedance as i32, v1::ControllerKind::Apf as i32],
            ..Default::default()
        });
    }
    request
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
    // Kill B while it holds a unit.
    let held =
        until(&db, &id, "a unit held by B", |rows| rows.iter().any(|r| r.1 == "pending" && ran_on(r, b_pid)))
            .await
            .into_iter()
            .find(|r| r.1 == "pending" && ran_on(r, b_pid))
            .map(|r| r.0)
            .expect("a held unit");
    let b_endpoint = b.endpoint();
    b.kill_9().expect("killed");

    // Any replica answers for the study: wait on C, which did not start it.
    let mut ops = OperationsClient::new(connect(&c).await);
    let done = wait_done(&mut ops, &op.name).await;
    let distributed = formation_response(&done);
    let rows = units(&db, &id).await;
    assert_eq!(rows.len(), 24);
    assert!(rows.iter().all(|r| r.1 == "succeeded"), "no unit lost or failed: {rows:?}");
    let rerun = &rows[held as usize];
    assert!(
        rerun.3 >= 2 && !ran_on(rerun, b_pid),
        "the killed replica's unit ran again elsewhere: {rerun:?}"
    );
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
    // Only a server the project's script started can be stopped and started again here.
    let scripted = try_postgres_script("url").unwrap_or_default();
    if Some(scripted.as_str()) != std::env::var("SWARMGEAR_TEST_POSTGRES").ok().as_deref() {
        assert!(std::env::var_os("CI").is_none(), "CI runs PostgreSQL from scripts/postgres.sh");
        println!(
            "PostgreSQL restart test skipped: SWARMGEAR_TEST_POSTGRES is not scripts/postgres.sh's server"
        );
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
