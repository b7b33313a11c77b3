//! The one implementation of [`crate::Store`], written once in SQL that both backends run
//! unchanged (`$n` placeholders, row-value comparisons, `ON CONFLICT`, `RETURNING`, window
//! functions) and expanded per backend by [`impl_store!`]: sqlx's traits over a generic
//! `Database` need bounds on every type and executor, which a macro avoids.
//!
//! A backend type provides `writer()` (the pool every write goes through), `reader()` (reads),
//! `fail(sqlx::Error) -> StoreError` (its error classification) and the constant `BACKEND`.
//! The trial queries are in [`trials`].

#[macro_use]
pub(crate) mod trials;

/// Implements [`crate::Store`] for `$store` over the sqlx database `$db`.
macro_rules! impl_store {
    ($store:ty, $db:ty) => {
        trial_queries!($store, $db);

        #[async_trait::async_trait]
        impl $crate::Store for $store {
            fn backend(&self) -> &'static str {
                Self::BACKEND
            }

            async fn create_study(&self, new: $crate::NewStudy) -> Result<$crate::Created, $crate::StoreError> {
                use $crate::codec::*;
                let now = now_ms();
                let mut tx = self.writer().begin().await.map_err(|e| self.fail(e))?;
                let inserted = sqlx::query(
                    "INSERT INTO studies (id, request_id, display_name, kind, labels, state, seed, \
                     created_ms, updated_ms, request) \
                     VALUES ($1, $2, $3, $4, $5, 'queued', $6, $7, $7, $8) ON CONFLICT DO NOTHING",
                )
                .bind(&new.id)
                .bind(&new.request_id)
                .bind(&new.display_name)
                .bind(new.kind.as_str())
                .bind(encode_labels(&new.labels))
                .bind(new.seed as i64)
                .bind(now)
                .bind(&new.request)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?
                .rows_affected();
                if inserted == 0 {
                    // The unique request id (or, a caller's bug, the id) exists: with PostgreSQL
                    // the insert waited for a concurrent one to commit, so the row is visible.
                    let existing: Option<StudyRow> = if new.request_id.is_empty() {
                        None
                    } else {
                        sqlx::query_as(sqlx::AssertSqlSafe(format!(
                            "SELECT {STUDY_COLUMNS} FROM studies WHERE request_id = $1"
                        )))
                        .bind(&new.request_id)
                        .fetch_optional(&mut *tx)
                        .await
                        .map_err(|e| self.fail(e))?
                    };
                    tx.rollback().await.map_err(|e| self.fail(e))?;
                    return match existing {
                        Some(row) => Ok($crate::Created { study: row.into_study()?, created: false }),
                        None => Err($crate::StoreError::Invalid(format!("a study {} exists already", new.id))),
                    };
                }
                if !new.labels.is_empty() {
                    let mut qb = sqlx::QueryBuilder::<$db>::new("INSERT INTO study_labels (study_id, key, value) ");
                    qb.push_values(&new.labels, |mut row, (key, value)| {
                        row.push_bind(&new.id).push_bind(key).push_bind(value);
                    });
                    qb.build().execute(&mut *tx).await.map_err(|e| self.fail(e))?;
                }
                sqlx::query(
                    "INSERT INTO operations (name, study_id, done, created_ms, updated_ms) \
                     VALUES ($1, $2, FALSE, $3, $3)",
                )
                .bind(format!("operations/{}", new.id))
                .bind(&new.id)
                .bind(now)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
                let study = self.study_in(&mut *tx, &new.id).await?;
                tx.commit().await.map_err(|e| self.fail(e))?;
                let study = study.ok_or_else(|| $crate::StoreError::NotFound(new.id.clone()))?;
                Ok($crate::Created { study, created: true })
            }

            async fn get_study(&self, id: &str) -> Result<$crate::Study, $crate::StoreError> {
                let mut conn = self.reader().acquire().await.map_err(|e| self.fail(e))?;
                self.study_in(&mut *conn, id)
                    .await?
                    .ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))
            }

            async fn study_request(&self, id: &str) -> Result<Vec<u8>, $crate::StoreError> {
                sqlx::query_scalar("SELECT request FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(self.reader())
                    .await
                    .map_err(|e| self.fail(e))?
                    .ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))
            }

            async fn list_studies(
                &self,
                filter: &$crate::StudyFilter,
                page: &$crate::PageRequest,
            ) -> Result<$crate::Page<$crate::Study>, $crate::StoreError> {
                use $crate::codec::*;
                let size = page_size(page.size);
                let after = parse_study_token(&page.token)?;
                let mut qb = sqlx::QueryBuilder::<$db>::new(format!("SELECT {STUDY_COLUMNS} FROM studies s WHERE TRUE"));
                if let Some(kind) = filter.kind {
                    qb.push(" AND kind = ").push_bind(kind.as_str());
                }
                if let Some(state) = filter.state {
                    qb.push(" AND state = ").push_bind(state.as_str());
                }
                for (key, value) in &filter.labels {
                    qb.push(" AND EXISTS (SELECT 1 FROM study_labels l WHERE l.study_id = s.id AND l.key = ")
                        .push_bind(key.clone())
                        .push(" AND l.value = ")
                        .push_bind(value.clone())
                        .push(")");
                }
                if let Some((ms, id)) = after {
                    qb.push(" AND (created_ms, id) < (").push_bind(ms).push(", ").push_bind(id).push(")");
                }
                qb.push(" ORDER BY created_ms DESC, id DESC LIMIT ").push_bind((size + 1) as i64);
                let rows: Vec<StudyRow> =
                    qb.build_query_as().fetch_all(self.reader()).await.map_err(|e| self.fail(e))?;
                let more = rows.len() > size;
                let items = rows.into_iter().take(size).map(StudyRow::into_study).collect::<Result<Vec<_>, _>>()?;
                let next_token = match items.last() {
                    Some(last) if more => study_token(last),
                    _ => String::new(),
                };
                Ok($crate::Page { items, next_token })
            }

            async fn delete_study(&self, id: &str) -> Result<(), $crate::StoreError> {
                let mut tx = self.writer().begin().await.map_err(|e| self.fail(e))?;
                let state: Option<String> = sqlx::query_scalar("SELECT state FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(&mut *tx)
                    .await
                    .map_err(|e| self.fail(e))?;
                let state = $crate::StudyState::parse(&state.ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))?)?;
                if !state.is_done() {
                    return Err($crate::StoreError::Invalid(format!(
                        "study {id} is {}: cancel it and wait for it to end before deleting it",
                        state.as_str()
                    )));
                }
                sqlx::query("DELETE FROM studies WHERE id = $1")
                    .bind(id)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.fail(e))?;
                tx.commit().await.map_err(|e| self.fail(e))
            }

            async fn mark_running(&self, id: &str, stage: &str, budget: u64, resume: bool) -> Result<(), $crate::StoreError> {
                let done = sqlx::query(
                    "UPDATE studies SET state = 'running', stage = $2, budget = $3, resumed = resumed + $4, \
                     updated_ms = $5 WHERE id = $1",
                )
                .bind(id)
                .bind(stage)
                .bind(budget as i64)
                .bind(i64::from(resume))
                .bind($crate::codec::now_ms())
                .execute(self.writer())
                .await
                .map_err(|e| self.fail(e))?;
                Self::one_row(done.rows_affected(), id)
            }

            async fn append_trials(
                &self,
                id: &str,
                stage: &str,
                trials: &[$crate::NewTrial],
            ) -> Result<$crate::Checkpoint, $crate::StoreError> {
                self.append(id, stage, trials).await
            }

            async fn all_trials(&self, id: &str) -> Result<Vec<$crate::Trial>, $crate::StoreError> {
                self.trials_in_order(id).await
            }

            async fn trial_objectives(&self, id: &str, after: u64) -> Result<Vec<(u64, f64)>, $crate::StoreError> {
                self.objectives_after(id, after).await
            }

            async fn trials_by_id(&self, id: &str, ids: &[u64]) -> Result<Vec<$crate::Trial>, $crate::StoreError> {
                self.trials_with_ids(id, ids).await
            }

            async fn list_trials(
                &self,
                id: &str,
                filter: &$crate::TrialFilter,
                page: &$crate::PageRequest,
            ) -> Result<$crate::TrialPage, $crate::StoreError> {
                self.trial_page(id, filter, page).await
            }

            async fn best_trial(&self, id: &str) -> Result<Option<$crate::Trial>, $crate::StoreError> {
                self.best(id).await
            }

            async fn convergence(&self, id: &str, limit: usize) -> Result<Vec<$crate::ConvergencePoint>, $crate::StoreError> {
                self.improvements(id, limit).await
            }

            async fn finish(&self, id: &str, outcome: &$crate::Outcome) -> Result<(), $crate::StoreError> {
                use $crate::Outcome;
                let (state, result, error) = match outcome {
                    Outcome::Succeeded(bytes) => ($crate::StudyState::Succeeded, Some(bytes.clone()), None),
                    Outcome::Failed(error) => ($crate::StudyState::Failed, None, Some(error.clone())),
                    Outcome::Cancelled(message) => (
                        $crate::StudyState::Cancelled,
                        None,
                        Some($crate::StudyError { code: $crate::CANCELLED, message: message.clone() }),
                    ),
                };
                let now = $crate::codec::now_ms();
                let mut tx = self.writer().begin().await.map_err(|e| self.fail(e))?;
                let done = sqlx::query(
                    "UPDATE studies SET state = $2, result = $3, error_code = $4, error_message = $5, \
                     updated_ms = $6 WHERE id = $1",
                )
                .bind(id)
                .bind(state.as_str())
                .bind(result)
                .bind(error.as_ref().map(|e| i64::from(e.code)))
                .bind(error.map(|e| e.message))
                .bind(now)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
                Self::one_row(done.rows_affected(), id)?;
                sqlx::query("UPDATE operations SET done = TRUE, updated_ms = $2 WHERE study_id = $1")
                    .bind(id)
                    .bind(now)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.fail(e))?;
                tx.commit().await.map_err(|e| self.fail(e))
            }

            async fn study_result(&self, id: &str) -> Result<Option<Vec<u8>>, $crate::StoreError> {
                let row: Option<(Option<Vec<u8>>,)> = sqlx::query_as("SELECT result FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(self.reader())
                    .await
                    .map_err(|e| self.fail(e))?;
                row.map(|(result,)| result).ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))
            }

            async fn unfinished(&self) -> Result<Vec<$crate::Study>, $crate::StoreError> {
                use $crate::codec::*;
                let rows: Vec<StudyRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
                    "SELECT {STUDY_COLUMNS} FROM studies WHERE state IN ('queued', 'running') ORDER BY created_ms, id"
                )))
                .fetch_all(self.reader())
                .await
                .map_err(|e| self.fail(e))?;
                rows.into_iter().map(StudyRow::into_study).collect()
            }

            async fn request_cancel(&self, id: &str) -> Result<(), $crate::StoreError> {
                let done = sqlx::query("UPDATE studies SET cancel_requested = TRUE, updated_ms = $2 WHERE id = $1")
                    .bind(id)
                    .bind($crate::codec::now_ms())
                    .execute(self.writer())
                    .await
                    .map_err(|e| self.fail(e))?;
                Self::one_row(done.rows_affected(), id)
            }

            async fn cancel_requested(&self, id: &str) -> Result<bool, $crate::StoreError> {
                sqlx::query_scalar("SELECT cancel_requested FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(self.reader())
                    .await
                    .map_err(|e| self.fail(e))?
                    .ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))
            }

            async fn ping(&self) -> Result<(), $crate::StoreError> {
                sqlx::query("SELECT 1").execute(self.reader()).await.map_err(|e| self.fail(e))?;
                Ok(())
            }
        }
    };
}
