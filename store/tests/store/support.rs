//! Fixtures: a fresh store per test on each backend (a SQLite file in a temporary directory; a
//! fresh PostgreSQL database on the server `SWARMGEAR_TEST_POSTGRES` names), a raw connection
//! to look behind the store, and deterministic trial data.

use std::collections::BTreeMap;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqlitePool, SqlitePoolOptions};
use swarmgear_store::{NewStudy, NewTrial, Store, StudyKind, TrialState};

/// Which backend a test runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// Held by every PostgreSQL test; the test that stops the server takes it exclusively.
pub static PG_GATE: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

/// The PostgreSQL server's URL, or `None` (after saying so) when the tests must skip.
pub fn pg_url() -> Option<String> {
    match std::env::var("SWARMGEAR_TEST_POSTGRES") {
        Ok(url) if !url.is_empty() => Some(url),
        _ if std::env::var_os("CI").is_some() => {
            panic!("PostgreSQL is required in CI: set SWARMGEAR_TEST_POSTGRES (scripts/postgres.sh start)")
        }
        _ => {
            // Straight to stderr, past the test harness's capture, once: the run's output says so.
            static SAID: std::sync::Once = std::sync::Once::new();
            SAID.call_once(|| {
                use std::io::Write;
                let _ = writeln!(
                    std::io::stderr(),
                    "PostgreSQL tests skipped: SWARMGEAR_TEST_POSTGRES is not set (scripts/postgres.sh start)"
                );
            });
            None
        }
    }
}

/// A raw connection to a test's database.
#[derive(Debug, Clone)]
pub enum Raw {
    Sqlite(SqlitePool),
    Pg(PgPool),
}

impl Raw {
    /// A count (`$1` bound to `id`).
    pub async fn count(&self, sql: &'static str, id: &str) -> i64 {
        match self {
            Raw::Sqlite(p) => sqlx::query_scalar(sql).bind(id).fetch_one(p).await.unwrap(),
            Raw::Pg(p) => sqlx::query_scalar(sql).bind(id).fetch_one(p).await.unwrap(),
        }
    }

    /// Whether a study's operation is done.
    pub async fn operation_done(&self, id: &str) -> bool {
        let sql = "SELECT done FROM operations WHERE study_id = $1 AND name = 'operations/' || $1";
        match self {
            Raw::Sqlite(p) => sqlx::query_scalar(sql).bind(id).fetch_one(p).await.unwrap(),
            Raw::Pg(p) => sqlx::query_scalar(sql).bind(id).fetch_one(p).await.unwrap(),
        }
    }

    /// Applies the schema's migrations up to `version` only, as the previous release did.
    pub async fn migrate_to(&self, version: i64) {
        let dir = |backend: &str| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("migrations").join(backend)
        };
        match self {
            Raw::Sqlite(p) => {
                let m = sqlx::migrate::Migrator::new(dir("sqlite")).await.unwrap();
                m.run_to(version, p).await.unwrap();
            }
            Raw::Pg(p) => {
                let m = sqlx::migrate::Migrator::new(dir("postgres")).await.unwrap();
                m.run_to(version, p).await.unwrap();
            }
        }
    }

    pub async fn close(&self) {
        match self {
            Raw::Sqlite(p) => p.close().await,
            Raw::Pg(p) => p.close().await,
        }
    }
}

/// A fresh, empty database (nothing migrated yet) and how to reach it.
#[derive(Debug)]
pub struct Target {
    pub backend: Backend,
    pub url: String,
    pub raw: Raw,
    /// The SQLite file's directory.
    _dir: Option<tempfile::TempDir>,
    /// The PostgreSQL server's URL and the database's name, to drop it.
    pg: Option<(String, String)>,
    _gate: Option<tokio::sync::RwLockReadGuard<'static, ()>>,
}

static SEQ: AtomicU64 = AtomicU64::new(0);

/// A fresh database on `backend`; `None` when PostgreSQL tests skip.
pub async fn target(backend: Backend) -> Option<Target> {
    let gate = if backend == Backend::Postgres { Some(PG_GATE.read().await) } else { None };
    let mut t = target_ungated(backend).await?;
    t._gate = gate;
    Some(t)
}

/// A second fresh database for a test that holds [`PG_GATE`] already (through its first).
pub async fn target_ungated(backend: Backend) -> Option<Target> {
    match backend {
        Backend::Sqlite => {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("studies.db");
            let url = format!("sqlite://{}", path.display());
            let raw = SqlitePoolOptions::new()
                .max_connections(2)
                .connect_with(SqliteConnectOptions::from_str(&url).unwrap().create_if_missing(true))
                .await
                .unwrap();
            Some(Target { backend, url, raw: Raw::Sqlite(raw), _dir: Some(dir), pg: None, _gate: None })
        }
        Backend::Postgres => {
            let server = pg_url()?;
            let nanos =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
            let name = format!(
                "t_{}_{}_{}",
                std::process::id(),
                nanos % 1_000_000_000,
                SEQ.fetch_add(1, Ordering::Relaxed)
            );
            let admin = PgPool::connect(&server).await.expect("the PostgreSQL test server answers");
            sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
                .execute(&admin)
                .await
                .unwrap();
            admin.close().await;
            let url = database_url(&server, &name);
            let raw = PgPoolOptions::new().max_connections(2).connect(&url).await.unwrap();
            Some(Target {
                backend,
                url,
                raw: Raw::Pg(raw),
                _dir: None,
                pg: Some((server, name)),
                _gate: None,
            })
        }
    }
}

/// `server` with its database replaced by `name`.
pub fn database_url(server: &str, name: &str) -> String {
    let (base, query) = match server.split_once('?') {
        Some((b, q)) => (b, format!("?{q}")),
        None => (server, String::new()),
    };
    let (prefix, _) = base.rsplit_once('/').expect("a URL with a database");
    if prefix.ends_with('/') { format!("{base}/{name}{query}") } else { format!("{prefix}/{name}{query}") }
}

impl Target {
    /// Opens the store on this database (running its migrations).
    pub async fn open(&self) -> Arc<dyn Store> {
        swarmgear_store::open(&self.url).await.expect("the store opens")
    }

    /// Drops the PostgreSQL database (a failing test leaves it behind on the throw-away server).
    pub async fn finish(self) {
        self.raw.close().await;
        if let Some((server, name)) = &self.pg {
            let connect = PgConnectOptions::from_str(server).unwrap();
            let admin = PgPool::connect_with(connect).await.unwrap();
            sqlx::query(sqlx::AssertSqlSafe(format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)")))
                .execute(&admin)
                .await
                .unwrap();
            admin.close().await;
        }
    }
}

/// Runs a behaviour test `$name(&dyn Store, &Target)` on both backends, as
/// `$name::sqlite` and `$name::postgres`.
#[macro_export]
macro_rules! both {
    ($($name:ident),+ $(,)?) => {$(
        mod $name {
            use $crate::support::*;

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                let t = target(Backend::Sqlite).await.unwrap();
                let store = t.open().await;
                super::$name(&*store, &t).await;
                t.finish().await;
            }

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                let Some(t) = target(Backend::Postgres).await else { return };
                let store = t.open().await;
                super::$name(&*store, &t).await;
                drop(store);
                t.finish().await;
            }
        }
    )+};
}

/// A study to create.
pub fn new_study(id: &str, request_id: &str, kind: StudyKind, labels: &[(&str, &str)]) -> NewStudy {
    NewStudy {
        id: id.into(),
        request_id: request_id.into(),
        display_name: format!("study {id}"),
        kind,
        labels: labels.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect::<BTreeMap<_, _>>(),
        seed: u64::MAX - 7,
        request: vec![0, 1, 2, 255, id.len() as u8],
    }
}

/// A deterministic generator (splitmix64).
#[derive(Debug)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    pub fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Phases with LIKE wildcards and a case variant in them.
pub const PHASES: [&str; 6] = ["search:0", "search:1", "search_x", "search%y", "reference", "Search:0"];

/// `n` realistic trials: 4 named parameters, 6 terms, some failed (+inf), some objective ties.
pub fn trials(rng: &mut Rng, n: usize) -> Vec<NewTrial> {
    (0..n)
        .map(|_| {
            let failed = rng.below(10) == 0;
            let objective = if failed {
                f64::INFINITY
            } else if rng.below(8) == 0 {
                0.5 // ties, to test the (objective, id) order
            } else {
                rng.unit() * 10.0
            };
            NewTrial {
                scope: rng.below(3) as u32,
                phase: PHASES[rng.below(PHASES.len() as u64) as usize].into(),
                params: ["mass_kg", "damping_n_s_m", "stiffness_n_m", "velocity_gain_n_s_m"]
                    .iter()
                    .map(|n| (n.to_string(), rng.unit() * 3.0))
                    .collect(),
                objective,
                terms: ["tracking", "spacing", "effort", "smoothness", "overshoot", "settling"]
                    .iter()
                    .map(|n| (n.to_string(), if failed { f64::INFINITY } else { rng.unit() }))
                    .collect(),
                state: if failed { TrialState::Failed } else { TrialState::Complete },
            }
        })
        .collect()
}
