//! The trial queries (appending a batch, listings, the best trial, the convergence curve) and
//! the helpers the study queries share, as inherent methods expanded per backend. The
//! convergence curve is kept as it grows: each batch records the trials that improved the
//! running best (table `improvements`), so reading it costs its length, not the trials.
//!
//! "Finite" is `objective < +inf AND objective > -inf` with the infinities bound as
//! parameters, which both backends compare exactly.

/// Expands the trial queries and helpers for `$store` over the sqlx database `$db`.
macro_rules! trial_queries {
    ($store:ty, $db:ty) => {
        /// Narrows a trial query (after `WHERE study_id = …`) by `filter`.
        fn push_trial_filter(qb: &mut sqlx::QueryBuilder<$db>, filter: &$crate::TrialFilter) {
            if let Some(state) = filter.state {
                qb.push(" AND state = ").push_bind(state.as_str());
            }
            if let Some(min) = filter.min_objective {
                qb.push(" AND objective >= ").push_bind(min);
            }
            if let Some(max) = filter.max_objective {
                qb.push(" AND objective <= ").push_bind(max);
            }
            if let Some(scope) = filter.scope {
                qb.push(" AND scope = ").push_bind(i64::from(scope));
            }
            if !filter.phase_prefix.is_empty() {
                qb.push(" AND phase LIKE ")
                    .push_bind($crate::codec::like_prefix(&filter.phase_prefix))
                    .push(" ESCAPE '\\'");
            }
        }

        impl $store {
            /// One study read on `conn` (a transaction's or a reader's).
            async fn study_in(
                &self,
                conn: &mut <$db as sqlx::Database>::Connection,
                id: &str,
            ) -> Result<Option<$crate::Study>, $crate::StoreError> {
                use $crate::codec::*;
                let row: Option<StudyRow> =
                    sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT {STUDY_COLUMNS} FROM studies WHERE id = $1")))
                        .bind(id)
                        .fetch_optional(&mut *conn)
                        .await
                        .map_err(|e| self.fail(e))?;
                row.map(StudyRow::into_study).transpose()
            }

            /// `NotFound` unless an update touched the study's row.
            fn one_row(rows: u64, id: &str) -> Result<(), $crate::StoreError> {
                if rows == 0 { Err($crate::StoreError::NotFound(id.to_owned())) } else { Ok(()) }
            }

            /// A study's evaluation count; `NotFound` for an unknown study.
            async fn evaluations(&self, id: &str) -> Result<i64, $crate::StoreError> {
                sqlx::query_scalar("SELECT evaluations FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(self.reader())
                    .await
                    .map_err(|e| self.fail(e))?
                    .ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))
            }

            async fn append(
                &self,
                id: &str,
                stage: &str,
                trials: &[$crate::NewTrial],
            ) -> Result<$crate::Checkpoint, $crate::StoreError> {
                use $crate::codec::*;
                check_batch(trials)?;
                let encoded: Vec<(String, String)> =
                    trials.iter().map(|t| (encode_pairs(&t.params), encode_pairs(&t.terms))).collect();
                let n = trials.len() as i64;
                let now = now_ms();
                let mut tx = self.writer().begin().await.map_err(|e| self.fail(e))?;
                // Taking the row first (PostgreSQL locks it) serialises appends to one study.
                let counts: Option<(i64, Option<f64>)> = sqlx::query_as(
                    "UPDATE studies SET evaluations = evaluations + $2, stage = $3, updated_ms = $4 \
                     WHERE id = $1 RETURNING evaluations, best_objective",
                )
                .bind(id)
                .bind(n)
                .bind(stage)
                .bind(now)
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
                let (evaluations, old_best) = counts.ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))?;
                let best = lower(old_best, batch_best(trials));
                if best != old_best {
                    sqlx::query("UPDATE studies SET best_objective = $2 WHERE id = $1")
                        .bind(id)
                        .bind(best)
                        .execute(&mut *tx)
                        .await
                        .map_err(|e| self.fail(e))?;
                }
                let first = evaluations - n + 1;
                for chunk in improvements(old_best, first, trials).chunks(TRIALS_PER_INSERT) {
                    let mut qb =
                        sqlx::QueryBuilder::<$db>::new("INSERT INTO improvements (study_id, evaluation, best_objective) ");
                    qb.push_values(chunk, |mut row, (evaluation, objective)| {
                        row.push_bind(id).push_bind(*evaluation).push_bind(*objective);
                    });
                    qb.build().execute(&mut *tx).await.map_err(|e| self.fail(e))?;
                }
                for (chunk, (trials, encoded)) in
                    trials.chunks(TRIALS_PER_INSERT).zip(encoded.chunks(TRIALS_PER_INSERT)).enumerate()
                {
                    let base = first + (chunk * TRIALS_PER_INSERT) as i64;
                    let mut qb = sqlx::QueryBuilder::<$db>::new(
                        "INSERT INTO trials (study_id, id, scope, phase, params, objective, terms, state, created_ms) ",
                    );
                    qb.push_values(trials.iter().zip(encoded).enumerate(), |mut row, (i, (t, (params, terms)))| {
                        row.push_bind(id)
                            .push_bind(base + i as i64)
                            .push_bind(i64::from(t.scope))
                            .push_bind(t.phase.as_str())
                            .push_bind(params.as_str())
                            .push_bind(t.objective)
                            .push_bind(terms.as_str())
                            .push_bind(t.state.as_str())
                            .push_bind(now);
                    });
                    qb.build().execute(&mut *tx).await.map_err(|e| self.fail(e))?;
                }
                sqlx::query(
                    "INSERT INTO checkpoints (study_id, evaluations, best_objective, at_ms) VALUES ($1, $2, $3, $4)",
                )
                .bind(id)
                .bind(evaluations)
                .bind(best)
                .bind(now)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
                tx.commit().await.map_err(|e| self.fail(e))?;
                Ok($crate::Checkpoint { evaluations: evaluations as u64, best_objective: best, at_ms: now })
            }

            async fn trials_in_order(&self, id: &str) -> Result<Vec<$crate::Trial>, $crate::StoreError> {
                use $crate::codec::*;
                let mut tx = self.reader().begin().await.map_err(|e| self.fail(e))?;
                let known: Option<i64> = sqlx::query_scalar("SELECT evaluations FROM studies WHERE id = $1")
                    .bind(id)
                    .fetch_optional(&mut *tx)
                    .await
                    .map_err(|e| self.fail(e))?;
                known.ok_or_else(|| $crate::StoreError::NotFound(id.to_owned()))?;
                let rows: Vec<TrialRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
                    "SELECT {TRIAL_COLUMNS} FROM trials WHERE study_id = $1 ORDER BY id"
                )))
                .bind(id)
                .fetch_all(&mut *tx)
                .await
                .map_err(|e| self.fail(e))?;
                tx.commit().await.map_err(|e| self.fail(e))?;
                rows.into_iter().map(TrialRow::into_trial).collect()
            }

            async fn trial_page(
                &self,
                id: &str,
                filter: &$crate::TrialFilter,
                page: &$crate::PageRequest,
            ) -> Result<$crate::TrialPage, $crate::StoreError> {
                use $crate::codec::*;
                check_trial_filter(filter)?;
                let size = page_size(page.size);
                let cursor = parse_trial_token(filter.order, &page.token)?;
                let evaluations = self.evaluations(id).await?;
                let total = if is_unfiltered(filter) {
                    evaluations
                } else {
                    let mut qb = sqlx::QueryBuilder::<$db>::new("SELECT COUNT(*) FROM trials WHERE study_id = ");
                    qb.push_bind(id);
                    push_trial_filter(&mut qb, filter);
                    qb.build_query_scalar().fetch_one(self.reader()).await.map_err(|e| self.fail(e))?
                };
                let mut qb =
                    sqlx::QueryBuilder::<$db>::new(format!("SELECT {TRIAL_COLUMNS} FROM trials WHERE study_id = "));
                qb.push_bind(id);
                push_trial_filter(&mut qb, filter);
                match cursor {
                    Some(TrialCursor::Id(after)) => {
                        qb.push(" AND id > ").push_bind(after);
                    }
                    Some(TrialCursor::Objective(objective, after)) => {
                        qb.push(" AND (objective, id) > (").push_bind(objective).push(", ").push_bind(after).push(")");
                    }
                    None => {}
                }
                qb.push(match filter.order {
                    $crate::TrialOrder::Id => " ORDER BY id",
                    $crate::TrialOrder::Objective => " ORDER BY objective, id",
                });
                qb.push(" LIMIT ").push_bind((size + 1) as i64);
                let rows: Vec<TrialRow> = qb.build_query_as().fetch_all(self.reader()).await.map_err(|e| self.fail(e))?;
                let more = rows.len() > size;
                let items = rows.into_iter().take(size).map(TrialRow::into_trial).collect::<Result<Vec<_>, _>>()?;
                let next_token = match items.last() {
                    Some(last) if more => trial_token(filter.order, last),
                    _ => String::new(),
                };
                Ok($crate::TrialPage { page: $crate::Page { items, next_token }, total: total as u64 })
            }

            async fn objectives_after(&self, id: &str, after: u64) -> Result<Vec<(u64, f64)>, $crate::StoreError> {
                self.evaluations(id).await?;
                let rows: Vec<(i64, f64)> =
                    sqlx::query_as("SELECT id, objective FROM trials WHERE study_id = $1 AND id > $2 ORDER BY id")
                        .bind(id)
                        .bind(i64::try_from(after).unwrap_or(i64::MAX))
                        .fetch_all(self.reader())
                        .await
                        .map_err(|e| self.fail(e))?;
                Ok(rows.into_iter().map(|(trial, objective)| (trial as u64, objective)).collect())
            }

            async fn trials_with_ids(&self, id: &str, ids: &[u64]) -> Result<Vec<$crate::Trial>, $crate::StoreError> {
                use $crate::codec::*;
                self.evaluations(id).await?;
                let mut trials = Vec::with_capacity(ids.len());
                // Chunks well under both backends' bound-parameter limits.
                for chunk in ids.chunks(500) {
                    let mut qb =
                        sqlx::QueryBuilder::<$db>::new(format!("SELECT {TRIAL_COLUMNS} FROM trials WHERE study_id = "));
                    qb.push_bind(id).push(" AND id IN (");
                    let mut list = qb.separated(", ");
                    for &trial in chunk {
                        list.push_bind(i64::try_from(trial).unwrap_or(i64::MAX));
                    }
                    qb.push(") ORDER BY id");
                    let rows: Vec<TrialRow> =
                        qb.build_query_as().fetch_all(self.reader()).await.map_err(|e| self.fail(e))?;
                    for row in rows {
                        trials.push(row.into_trial()?);
                    }
                }
                trials.sort_by_key(|t| t.id);
                Ok(trials)
            }

            async fn best(&self, id: &str) -> Result<Option<$crate::Trial>, $crate::StoreError> {
                use $crate::codec::*;
                self.evaluations(id).await?;
                let row: Option<TrialRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
                    "SELECT {TRIAL_COLUMNS} FROM trials WHERE study_id = $1 AND objective < $2 AND objective > $3 \
                     ORDER BY objective, id LIMIT 1"
                )))
                .bind(id)
                .bind(f64::INFINITY)
                .bind(f64::NEG_INFINITY)
                .fetch_optional(self.reader())
                .await
                .map_err(|e| self.fail(e))?;
                row.map(TrialRow::into_trial).transpose()
            }

            async fn improvements(
                &self,
                id: &str,
                limit: usize,
            ) -> Result<Vec<$crate::ConvergencePoint>, $crate::StoreError> {
                self.evaluations(id).await?;
                // Recorded with each batch (and by migration 0002 for older studies).
                let rows: Vec<(i64, f64)> = sqlx::query_as(
                    "SELECT evaluation, best_objective FROM improvements WHERE study_id = $1 \
                     ORDER BY evaluation DESC LIMIT $2",
                )
                .bind(id)
                .bind(i64::try_from(limit).unwrap_or(i64::MAX))
                .fetch_all(self.reader())
                .await
                .map_err(|e| self.fail(e))?;
                Ok(rows
                    .into_iter()
                    .rev()
                    .map(|(evaluation, best_objective)| $crate::ConvergencePoint {
                        evaluation: evaluation as u64,
                        best_objective,
                    })
                    .collect())
            }
        }
    };
}
