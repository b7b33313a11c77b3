//! The work units of a study in PostgreSQL (`study_units`, store migration 0003) and their jobs
//! in graphile_worker's queue. Every write here is one transaction, and each keeps the one
//! invariant the scale-out rests on: a unit's job exists until the unit has an outcome, and the
//! study's reduce job is queued by the same transaction that records its last outcome.

use sqlx::PgPool;
use swarmgear_store::StoreError;
use swarmgear_store::postgres::classify;

/// graphile_worker's task names.
pub const UNIT_TASK: &str = "swarmgear_unit";
/// See [`UNIT_TASK`].
pub const REDUCE_TASK: &str = "swarmgear_reduce";
/// Attempts a unit's job gets before its last error is recorded as the unit's failure (a unit
/// whose tuning fails deterministically, say FAILED_PRECONDITION, fails at its first attempt;
/// the retries are for panics and a store gone away).
pub const MAX_ATTEMPTS: i32 = 4;

/// A unit's outcome, as its attempt hands it in.
#[derive(Debug, Clone, PartialEq)]
pub enum UnitOutcome {
    /// The unit's result: the packed response (a whole study) or the encoded candidate result.
    Succeeded(Vec<u8>),
    /// Its error (a gRPC code and message).
    Failed { code: i32, message: String },
    /// It was cancelled.
    Cancelled(String),
}

/// A recorded unit, as the reduce step reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitRow {
    /// Its index in the study.
    pub index: u32,
    /// `None` while pending.
    pub outcome: Option<UnitOutcome>,
    /// The worker that last claimed it.
    pub owner: Option<String>,
    /// Claim count (attempts that started it).
    pub claims: i32,
    /// When the last claim began and the outcome was written, ms since the epoch.
    pub claimed_ms: Option<i64>,
    /// See `claimed_ms`.
    pub done_ms: Option<i64>,
}

/// What recording an outcome did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recorded {
    /// Written; `last` when it was the study's last pending unit (its reduce job is queued).
    Written { last: bool },
    /// Refused: a newer attempt holds the unit's claim, or the unit already has an outcome.
    Fenced,
}

/// The units' SQL over the store's pool.
#[derive(Debug, Clone)]
pub struct Units {
    pool: PgPool,
    location: String,
}

impl Units {
    /// Units in the database of `pool` (`location` names it in errors).
    pub fn new(pool: PgPool, location: String) -> Self {
        Self { pool, location }
    }

    fn fail(&self, e: sqlx::Error) -> StoreError {
        classify(&self.location, e)
    }

    /// Gives study `id` its `count` units and queues a job for each unit it did not have yet
    /// (idempotent: a repeated plan adds nothing). Returns how many units were new.
    pub async fn plan(&self, id: &str, count: u32) -> Result<u32, StoreError> {
        let mut tx = self.pool.begin().await.map_err(|e| self.fail(e))?;
        let new: Vec<(i32,)> = sqlx::query_as(
            "INSERT INTO study_units (study_id, idx) SELECT $1, g FROM generate_series(0, $2 - 1) AS g \
             ON CONFLICT DO NOTHING RETURNING idx",
        )
        .bind(id)
        .bind(i32::try_from(count).unwrap_or(i32::MAX))
        .fetch_all(&mut *tx)
        .await
        .map_err(|e| self.fail(e))?;
        let indices: Vec<i32> = new.iter().map(|(i,)| *i).collect();
        if !indices.is_empty() {
            sqlx::query(
                "SELECT graphile_worker.add_job($1, json_build_object('study', $2::text, 'index', i), \
                 max_attempts => $3, job_key => 'unit:' || $2 || ':' || i, job_key_mode => 'unsafe_dedupe') \
                 FROM unnest($4::int[]) AS i",
            )
            .bind(UNIT_TASK)
            .bind(id)
            .bind(MAX_ATTEMPTS)
            .bind(&indices)
            .execute(&mut *tx)
            .await
            .map_err(|e| self.fail(e))?;
        }
        tx.commit().await.map_err(|e| self.fail(e))?;
        Ok(u32::try_from(indices.len()).unwrap_or(u32::MAX))
    }

    /// How many units study `id` has (0: not planned).
    pub async fn count(&self, id: &str) -> Result<u32, StoreError> {
        let (n,): (i64,) = sqlx::query_as("SELECT count(*) FROM study_units WHERE study_id = $1")
            .bind(id)
            .fetch_one(&self.pool)
            .await
            .map_err(|e| self.fail(e))?;
        Ok(u32::try_from(n).unwrap_or(u32::MAX))
    }

    /// Claims pending unit `index` of study `id` for `owner`: the claim's fencing token, or
    /// `None` when the unit already has an outcome (or the study is gone).
    pub async fn claim(&self, id: &str, index: u32, owner: &str) -> Result<Option<i32>, StoreError> {
        let claim: Option<(i32,)> = sqlx::query_as(
            "UPDATE study_units SET claims = claims + 1, owner = $3, claimed_ms = $4 \
             WHERE study_id = $1 AND idx = $2 AND state = 'pending' RETURNING claims",
        )
        .bind(id)
        .bind(i32::try_from(index).unwrap_or(i32::MAX))
        .bind(owner)
        .bind(swarmgear_store::now_ms())
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| self.fail(e))?;
        Ok(claim.map(|(c,)| c))
    }

    /// Records the outcome of the attempt holding claim `token`; refused when a newer claim
    /// exists. The study's last outcome queues its reduce job in the same transaction.
    pub async fn record(
        &self,
        id: &str,
        index: u32,
        token: i32,
        outcome: &UnitOutcome,
    ) -> Result<Recorded, StoreError> {
        let (state, result, code, message): (&str, Option<&[u8]>, Option<i32>, Option<&str>) = match outcome {
            UnitOutcome::Succeeded(bytes) => ("succeeded", Some(bytes), None, None),
            UnitOutcome::Failed { code, message } => ("failed", None, Some(*code), Some(message)),
            UnitOutcome::Cancelled(message) => {
                ("cancelled", None, Some(swarmgear_store::CANCELLED), Some(message))
            }
        };
        let mut tx = self.pool.begin().await.map_err(|e| self.fail(e))?;
        // The study's row serialises the outcomes of its units, so exactly one transaction
        // sees the last pending unit go.
        sqlx::query("SELECT 1 FROM studies WHERE id = $1 FOR UPDATE")
            .bind(id)
            .execute(&mut *tx)
            .await
            .map_err(|e| self.fail(e))?;
        let written = sqlx::query(
            "UPDATE study_units SET state = $4, result = $5, error_code = $6, error_message = $7, done_ms = $8 \
             WHERE study_id = $1 AND idx = $2 AND claims = $3 AND state = 'pending'",
        )
        .bind(id)
        .bind(i32::try_from(index).unwrap_or(i32::MAX))
        .bind(token)
        .bind(state)
        .bind(result)
        .bind(code)
        .bind(message)
        .bind(swarmgear_store::now_ms())
        .execute(&mut *tx)
        .await
        .map_err(|e| self.fail(e))?
        .rows_affected();
        if written == 0 {
            return Ok(Recorded::Fenced);
        }
        let (pending,): (i64,) =
            sqlx::query_as("SELECT count(*) FROM study_units WHERE study_id = $1 AND state = 'pending'")
                .bind(id)
                .fetch_one(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
        let last = pending == 0;
        if last {
            queue_reduce(&mut tx, id).await.map_err(|e| self.fail(e))?;
        } else {
            // graphile_worker's slots take one job per wake-up (a notification on its
            // `jobs:insert` channel, else its poll): wake them, at commit, for the units left,
            // so a worker finishing a unit starts the next at once rather than at the next poll.
            sqlx::query("SELECT pg_notify('jobs:insert', '')")
                .execute(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
        }
        tx.commit().await.map_err(|e| self.fail(e))?;
        Ok(Recorded::Written { last })
    }

    /// Queues study `id`'s reduce job again when every unit has an outcome (a reduce that ran
    /// out of attempts, say while the store was away); whether it did.
    pub async fn requeue_reduce_if_complete(&self, id: &str) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await.map_err(|e| self.fail(e))?;
        let (total, pending): (i64, i64) = sqlx::query_as(
            "SELECT count(*), count(*) FILTER (WHERE state = 'pending') FROM study_units WHERE study_id = $1",
        )
        .bind(id)
        .fetch_one(&mut *tx)
        .await
        .map_err(|e| self.fail(e))?;
        let complete = total > 0 && pending == 0;
        if complete {
            queue_reduce(&mut tx, id).await.map_err(|e| self.fail(e))?;
        }
        tx.commit().await.map_err(|e| self.fail(e))?;
        Ok(complete)
    }

    /// Every unit of study `id`, in index order.
    pub async fn rows(&self, id: &str) -> Result<Vec<UnitRow>, StoreError> {
        type Row = (
            i32,
            String,
            Option<Vec<u8>>,
            Option<i32>,
            Option<String>,
            Option<String>,
            i32,
            Option<i64>,
            Option<i64>,
        );
        let rows: Vec<Row> = sqlx::query_as(
            "SELECT idx, state, result, error_code, error_message, owner, claims, claimed_ms, done_ms \
             FROM study_units WHERE study_id = $1 ORDER BY idx",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await
        .map_err(|e| self.fail(e))?;
        rows.into_iter()
            .map(|(idx, state, result, code, message, owner, claims, claimed_ms, done_ms)| {
                let message = message.unwrap_or_default();
                let outcome = match state.as_str() {
                    "pending" => None,
                    "succeeded" => Some(UnitOutcome::Succeeded(result.unwrap_or_default())),
                    "failed" => Some(UnitOutcome::Failed { code: code.unwrap_or(2), message }),
                    "cancelled" => Some(UnitOutcome::Cancelled(message)),
                    other => {
                        return Err(StoreError::Refused(format!(
                            "unit {idx} of study {id} has state {other:?}"
                        )));
                    }
                };
                Ok(UnitRow {
                    index: u32::try_from(idx).unwrap_or(0),
                    outcome,
                    owner,
                    claims,
                    claimed_ms,
                    done_ms,
                })
            })
            .collect()
    }
}

/// Queues the study's reduce job (one per study: a repeat while it waits adds nothing).
async fn queue_reduce(tx: &mut sqlx::PgConnection, id: &str) -> Result<(), sqlx::Error> {
    sqlx::query(
        "SELECT graphile_worker.add_job($1, json_build_object('study', $2::text), max_attempts => $3, \
         job_key => 'reduce:' || $2, job_key_mode => 'unsafe_dedupe')",
    )
    .bind(REDUCE_TASK)
    .bind(id)
    .bind(MAX_ATTEMPTS)
    .execute(tx)
    .await
    .map(|_| ())
}
