//! Faults and their classification: a corrupt, a locked and a full SQLite file; PostgreSQL
//! connections killed and the server stopped mid-study.

use std::str::FromStr;
use std::time::Duration;

use sqlx::Connection;
use sqlx::sqlite::{SqliteConnectOptions, SqliteConnection};
use swarmgear_store::postgres::{PgOptions, PgStore};
use swarmgear_store::sqlite::{SqliteOptions, SqliteStore};
use swarmgear_store::{Store, StoreError, StudyKind};

use crate::support::*;

#[tokio::test]
async fn sqlite_corrupt_file_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("garbage.db");
    let mut rng = Rng(1);
    std::fs::write(&path, (0..65536).map(|_| rng.next() as u8).collect::<Vec<u8>>()).unwrap();
    let err = SqliteStore::open(&format!("sqlite://{}", path.display())).await.unwrap_err();
    match err {
        StoreError::Refused(m) => {
            assert!(m.contains(&path.display().to_string()), "{m}");
            assert!(m.contains("not a database"), "{m}");
        }
        other => panic!("expected Refused, got {other:?}"),
    }
}

#[tokio::test]
async fn sqlite_locked_file_is_unavailable_and_readers_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("s.db").display());
    let options = SqliteOptions { busy_timeout: Duration::from_millis(200), ..Default::default() };
    let store = SqliteStore::open_with(&url, &options).await.unwrap();
    store.create_study(new_study("a", "", StudyKind::Gait, &[])).await.unwrap();
    let mut other =
        SqliteConnection::connect_with(&SqliteConnectOptions::from_str(&url).unwrap()).await.unwrap();
    sqlx::query("BEGIN EXCLUSIVE").execute(&mut other).await.unwrap();
    match store.create_study(new_study("b", "", StudyKind::Gait, &[])).await {
        Err(StoreError::Unavailable(m)) => assert!(m.contains("locked") && m.contains("s.db"), "{m}"),
        other => panic!("expected Unavailable, got {other:?}"),
    }
    let appended = store.append_trials("a", "gait", &trials(&mut Rng(2), 3)).await;
    assert!(matches!(appended, Err(StoreError::Unavailable(_))), "{appended:?}");
    assert_eq!(store.get_study("a").await.unwrap().evaluations, 0, "readers are not blocked");
    sqlx::query("COMMIT").execute(&mut other).await.unwrap();
    store.create_study(new_study("b", "", StudyKind::Gait, &[])).await.unwrap();
    assert_eq!(store.append_trials("a", "gait", &trials(&mut Rng(2), 3)).await.unwrap().evaluations, 3);
}

#[tokio::test]
async fn sqlite_full_disk_is_refused_and_keeps_what_was_committed() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("small.db").display());
    let options = SqliteOptions { max_page_count: Some(64), ..Default::default() };
    let store = SqliteStore::open_with(&url, &options).await.unwrap();
    store.create_study(new_study("s", "", StudyKind::Formation, &[])).await.unwrap();
    let mut rng = Rng(3);
    let mut committed = Vec::new();
    let err = loop {
        let batch = trials(&mut rng, 100);
        match store.append_trials("s", "formation", &batch).await {
            Ok(_) => committed.extend(batch),
            Err(e) => break e,
        }
        assert!(committed.len() < 100_000, "64 pages never filled");
    };
    match &err {
        StoreError::Refused(m) => assert!(m.contains("disk is full") && m.contains("small.db"), "{m}"),
        other => panic!("expected Refused, got {other:?}"),
    }
    assert!(!committed.is_empty());
    let stored = store.all_trials("s").await.unwrap();
    assert_eq!(
        stored.iter().map(|t| t.trial.clone()).collect::<Vec<_>>(),
        committed,
        "committed trials readable"
    );
    assert_eq!(
        store.get_study("s").await.unwrap().evaluations,
        committed.len() as u64,
        "the failed batch left nothing"
    );
    store.set_max_page_count(None).await.unwrap();
    let cp = store.append_trials("s", "formation", &trials(&mut rng, 100)).await.unwrap();
    assert_eq!(cp.evaluations, committed.len() as u64 + 100);
}

/// The port of a PostgreSQL URL.
fn port_of(url: &str) -> Option<u16> {
    let host = url.split('@').next_back()?.split('/').next()?;
    host.rsplit_once(':')?.1.parse().ok()
}

/// `scripts/postgres.sh CMD` for the server at `url`, when the script started that server.
fn script(url: &str, command: &str) -> Option<String> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/postgres.sh");
    let out = std::process::Command::new("bash")
        .arg(script)
        .arg(command)
        .env("SWARMGEAR_PG_PORT", port_of(url)?.to_string())
        .output()
        .ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_connections_killed_and_server_stopped_mid_study() {
    let Some(server) = pg_url() else { return };
    // Only this test runs against the server while it is stopped.
    let _exclusive = PG_GATE.write().await;
    let t = target_ungated(Backend::Postgres).await.unwrap();
    let options = PgOptions { max_connections: 4, acquire_timeout: Duration::from_secs(2) };
    let store = PgStore::open_with(&t.url, &options).await.unwrap();
    store.create_study(new_study("s", "", StudyKind::Gait, &[])).await.unwrap();
    let mut rng = Rng(4);
    let first = trials(&mut rng, 50);
    store.append_trials("s", "gait", &first).await.unwrap();

    // Every connection of the pool killed from the server side: the pool replaces them.
    let Raw::Pg(raw) = &t.raw else { unreachable!() };
    let name = t.url.rsplit('/').next().unwrap().split('?').next().unwrap();
    let killed: Vec<bool> = sqlx::query_scalar(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = $1 AND pid <> pg_backend_pid()",
    )
    .bind(name)
    .fetch_all(raw)
    .await
    .unwrap();
    assert!(!killed.is_empty());
    let mut answered = false;
    for _ in 0..3 {
        match store.get_study("s").await {
            Ok(s) => {
                assert_eq!(s.evaluations, 50);
                answered = true;
                break;
            }
            Err(StoreError::Unavailable(_)) => {}
            Err(other) => panic!("a killed connection must be Unavailable, not {other:?}"),
        }
    }
    assert!(answered, "the pool reconnects after its connections were killed");

    let running = script(&server, "url").is_some_and(|u| port_of(&u) == port_of(&server));
    if !running {
        println!("PostgreSQL restart part skipped: the server was not started by scripts/postgres.sh");
    } else {
        script(&server, "pause").expect("scripts/postgres.sh pause");
        let appended = store.append_trials("s", "gait", &trials(&mut rng, 10)).await;
        let read = store.get_study("s").await;
        script(&server, "resume").expect("scripts/postgres.sh resume");
        match appended {
            Err(StoreError::Unavailable(m)) => {
                assert!(m.contains("127.0.0.1") && !m.contains("swarmgear@"), "{m}")
            }
            other => panic!("a stopped server must be Unavailable, not {other:?}"),
        }
        assert!(matches!(read, Err(StoreError::Unavailable(_))), "{read:?}");
        // back: the same store works again and nothing committed was lost
        let mut back = None;
        for _ in 0..10 {
            match store.append_trials("s", "gait", &trials(&mut rng, 10)).await {
                Ok(cp) => {
                    back = Some(cp);
                    break;
                }
                Err(StoreError::Unavailable(_)) => tokio::time::sleep(Duration::from_millis(300)).await,
                Err(other) => panic!("{other:?}"),
            }
        }
        assert_eq!(back.expect("the pool recovers").evaluations, 60);
        assert_eq!(
            store.all_trials("s").await.unwrap()[..50].iter().map(|t| t.trial.clone()).collect::<Vec<_>>(),
            first
        );
    }
    store.close().await;
    let refused = PgStore::open_with(
        &database_url(&server.replace(&format!(":{}", port_of(&server).unwrap()), ":1"), name),
        &options,
    )
    .await;
    assert!(matches!(refused, Err(StoreError::Unavailable(_))), "nothing listens on port 1: {refused:?}");
    t.finish().await;
}
