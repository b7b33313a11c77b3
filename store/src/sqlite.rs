//! The embedded backend: one SQLite file in WAL mode, one writer connection that every write
//! goes through (SQLite has one writer at a time; queueing in the pool beats spinning on
//! `SQLITE_BUSY`) and a pool of readers that WAL lets read while the writer writes.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

use crate::StoreError;

/// The schema, applied at open.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");

/// How to open a SQLite store beyond its URL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SqliteOptions {
    /// How long a statement waits for a lock another process holds before the store reports
    /// `Unavailable`. Default 5 s.
    pub busy_timeout: Duration,
    /// Largest file in pages (`PRAGMA max_page_count` on the writer): writes past it fail as a
    /// full disk would. Default `None` (SQLite's own limit); tests use it to fill a "disk".
    pub max_page_count: Option<u32>,
    /// Reader connections. Default 4.
    pub readers: u32,
}

impl Default for SqliteOptions {
    fn default() -> Self {
        Self { busy_timeout: Duration::from_secs(5), max_page_count: None, readers: 4 }
    }
}

/// A study store in one SQLite file.
#[derive(Debug, Clone)]
pub struct SqliteStore {
    path: PathBuf,
    writer: SqlitePool,
    reader: SqlitePool,
}

impl SqliteStore {
    pub(crate) const BACKEND: &'static str = "sqlite";

    /// Opens (creating when missing) the store at `sqlite://PATH` with default options.
    pub async fn open(url: &str) -> Result<Self, StoreError> {
        Self::open_with(url, &SqliteOptions::default()).await
    }

    /// Opens (creating when missing) the store at `sqlite://PATH` and brings its schema up to
    /// date.
    pub async fn open_with(url: &str, options: &SqliteOptions) -> Result<Self, StoreError> {
        let base = SqliteConnectOptions::from_str(url)
            .map_err(|e| StoreError::Invalid(format!("bad SQLite store URL {url:?}: {e}")))?
            .create_if_missing(true)
            .foreign_keys(true)
            .busy_timeout(options.busy_timeout)
            // LIKE compares as PostgreSQL's does (case-sensitive), for phase prefixes.
            .pragma("case_sensitive_like", "ON");
        let path = base.get_filename().to_owned();
        let mut write =
            base.clone().journal_mode(SqliteJournalMode::Wal).synchronous(SqliteSynchronous::Normal);
        if let Some(pages) = options.max_page_count {
            write = write.pragma("max_page_count", pages.to_string());
        }
        // One connection kept for the store's life (its per-connection pragmas stay set).
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .idle_timeout(None)
            .max_lifetime(None)
            .connect_with(write)
            .await
            .map_err(|e| classify(&path, e))?;
        MIGRATOR.run(&writer).await.map_err(|e| crate::migrate_error(e, |e| classify(&path, e)))?;
        // Readers open an existing WAL file: they need not (and under a writer's lock could
        // not) change the journal mode.
        let reader = SqlitePoolOptions::new()
            .max_connections(options.readers.max(1))
            .connect_with(base.create_if_missing(false))
            .await
            .map_err(|e| classify(&path, e))?;
        Ok(Self { path, writer, reader })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Changes the writer's page limit (see [`SqliteOptions::max_page_count`]); `None` lifts
    /// it to SQLite's maximum.
    pub async fn set_max_page_count(&self, pages: Option<u32>) -> Result<(), StoreError> {
        let pages = pages.unwrap_or(u32::MAX - 1);
        sqlx::query(sqlx::AssertSqlSafe(format!("PRAGMA max_page_count = {pages}")))
            .execute(&self.writer)
            .await
            .map_err(|e| self.fail(e))?;
        Ok(())
    }

    /// Closes both pools (waits for their connections to return).
    pub async fn close(&self) {
        self.reader.close().await;
        self.writer.close().await;
    }

    fn writer(&self) -> &SqlitePool {
        &self.writer
    }

    fn reader(&self) -> &SqlitePool {
        &self.reader
    }

    fn fail(&self, e: sqlx::Error) -> StoreError {
        classify(&self.path, e)
    }
}

impl_store!(SqliteStore, sqlx::Sqlite);

/// What an error of the SQLite store at `path` means for the caller.
pub fn classify(path: &Path, e: sqlx::Error) -> StoreError {
    let file = path.display();
    match &e {
        sqlx::Error::Database(db) => {
            let code: i32 = db.code().and_then(|c| c.parse().ok()).unwrap_or(1);
            // Extended result codes carry the primary code in their low byte.
            match code & 0xff {
                5 | 6 => StoreError::Unavailable(format!(
                    "SQLite store {file} is locked by another connection or process (SQLITE_BUSY/LOCKED): {}",
                    db.message()
                )),
                13 => StoreError::Refused(format!(
                    "SQLite store {file}: the disk is full or the file reached its size limit (SQLITE_FULL)"
                )),
                8 => StoreError::Refused(format!(
                    "SQLite store {file} is read-only (SQLITE_READONLY): {}",
                    db.message()
                )),
                11 => StoreError::Refused(format!(
                    "SQLite store {file} is corrupt (SQLITE_CORRUPT): {}",
                    db.message()
                )),
                26 => StoreError::Refused(format!(
                    "SQLite store {file}: the file is not a database (SQLITE_NOTADB)"
                )),
                14 => StoreError::Refused(format!(
                    "SQLite store {file} cannot be opened (SQLITE_CANTOPEN): {}",
                    db.message()
                )),
                10 => StoreError::Unavailable(format!(
                    "SQLite store {file}: disk I/O error (SQLITE_IOERR): {}",
                    db.message()
                )),
                19 => {
                    StoreError::Invalid(format!("SQLite store {file}: a constraint failed: {}", db.message()))
                }
                _ => StoreError::Refused(format!("SQLite store {file}: {}", db.message())),
            }
        }
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::WorkerCrashed => {
            StoreError::Unavailable(format!("SQLite store {file}: {e}"))
        }
        sqlx::Error::Io(io) => StoreError::Unavailable(format!("SQLite store {file}: {io}")),
        _ => StoreError::Refused(format!("SQLite store {file}: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn codes_classify() {
        let path = Path::new("/x/y.db");
        assert!(
            matches!(classify(path, sqlx::Error::PoolTimedOut), StoreError::Unavailable(m) if m.contains("/x/y.db"))
        );
        let io = std::io::Error::new(std::io::ErrorKind::ConnectionRefused, "no");
        assert!(matches!(classify(path, sqlx::Error::Io(io)), StoreError::Unavailable(_)));
    }
}
