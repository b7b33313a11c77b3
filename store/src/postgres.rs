//! The shared backend: PostgreSQL through one connection pool, for deployments where several
//! replicas serve the same studies. Same schema and semantics as the SQLite store.

use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};

use crate::StoreError;

/// The schema, applied at open.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// How to open a PostgreSQL store beyond its URL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PgOptions {
    /// Pool size. Default 8.
    pub max_connections: u32,
    /// How long an operation waits for a connection (including reconnecting to a server that
    /// went away) before the store reports `Unavailable`. Default 5 s.
    pub acquire_timeout: Duration,
}

impl Default for PgOptions {
    fn default() -> Self {
        Self { max_connections: 8, acquire_timeout: Duration::from_secs(5) }
    }
}

/// A study store in a PostgreSQL database.
#[derive(Debug, Clone)]
pub struct PgStore {
    /// `host:port/database`, for messages (never the password).
    location: String,
    pool: PgPool,
}

impl PgStore {
    pub(crate) const BACKEND: &'static str = "postgres";

    /// Connects to `postgres://USER[:PASSWORD]@HOST:PORT/DB` with default options.
    pub async fn open(url: &str) -> Result<Self, StoreError> {
        Self::open_with(url, &PgOptions::default()).await
    }

    /// Connects and brings the schema up to date.
    pub async fn open_with(url: &str, options: &PgOptions) -> Result<Self, StoreError> {
        let connect = PgConnectOptions::from_str(url).map_err(|_| {
            StoreError::Invalid("bad PostgreSQL store URL (postgres://USER@HOST:PORT/DB)".into())
        })?;
        let location = format!(
            "{}:{}/{}",
            connect.get_host(),
            connect.get_port(),
            connect.get_database().unwrap_or("postgres")
        );
        let pool = PgPoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .acquire_timeout(options.acquire_timeout)
            .connect_with(connect)
            .await
            .map_err(|e| classify(&location, e))?;
        MIGRATOR.run(&pool).await.map_err(|e| crate::migrate_error(e, |e| classify(&location, e)))?;
        Ok(Self { location, pool })
    }

    /// Where the store is: `host:port/database`.
    pub fn location(&self) -> &str {
        &self.location
    }

    /// The connection pool (the server's work units share the store's database).
    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    /// Closes the pool.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    fn writer(&self) -> &PgPool {
        &self.pool
    }

    fn reader(&self) -> &PgPool {
        &self.pool
    }

    fn fail(&self, e: sqlx::Error) -> StoreError {
        classify(&self.location, e)
    }
}

impl_store!(PgStore, sqlx::Postgres);

/// What an error of the PostgreSQL store at `location` (`host:port/db`) means for the caller.
pub fn classify(location: &str, e: sqlx::Error) -> StoreError {
    let at = format!("PostgreSQL store {location}");
    match &e {
        sqlx::Error::Database(db) => {
            let state = db.code().map(|c| c.into_owned()).unwrap_or_default();
            let message = db.message();
            match state.as_str() {
                "53100" => StoreError::Refused(format!("{at}: the server's disk is full (53100): {message}")),
                "25006" => StoreError::Refused(format!("{at} is read-only (25006): {message}")),
                "23505" | "23503" => {
                    StoreError::Invalid(format!("{at}: a constraint failed ({state}): {message}"))
                }
                // connection exceptions, shutdown, cannot connect now, too many connections,
                // out of memory, serialization failure, deadlock, lock timeout, query canceled
                s if s.starts_with("08")
                    || s.starts_with("57P")
                    || matches!(s, "53000" | "53200" | "53300" | "40001" | "40P01" | "55P03" | "57014") =>
                {
                    StoreError::Unavailable(format!("{at}: {message} ({state})"))
                }
                _ => StoreError::Refused(format!("{at}: {message} ({state})")),
            }
        }
        sqlx::Error::PoolTimedOut => {
            StoreError::Unavailable(format!("{at}: no connection within the timeout (is the server up?)"))
        }
        sqlx::Error::Io(io) => StoreError::Unavailable(format!("{at}: {io}")),
        sqlx::Error::PoolClosed
        | sqlx::Error::WorkerCrashed
        | sqlx::Error::Tls(_)
        | sqlx::Error::Protocol(_) => StoreError::Unavailable(format!("{at}: {e}")),
        _ => StoreError::Refused(format!("{at}: {e}")),
    }
}
