-- Work units of studies run by replicas sharing this database (swarmgear-server --workers K):
-- a study splits into units (a sweep's candidates, or the whole study as one unit) that any
-- replica's workers claim from the job queue (graphile_worker's schema). A unit's outcome is
-- written only by the attempt holding its latest claim (`claims` is the fencing token), so a
-- replica that lost its lease cannot overwrite the newer attempt's result. PostgreSQL only: the
-- embedded SQLite store has no replicas.
CREATE TABLE study_units (
    study_id      TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    idx           INTEGER NOT NULL,
    state         TEXT    NOT NULL DEFAULT 'pending',
    claims        INTEGER NOT NULL DEFAULT 0,
    owner         TEXT,
    claimed_ms    BIGINT,
    done_ms       BIGINT,
    result        BYTEA,
    error_code    INTEGER,
    error_message TEXT,
    PRIMARY KEY (study_id, idx)
);
CREATE INDEX study_units_pending ON study_units (study_id) WHERE state = 'pending';
