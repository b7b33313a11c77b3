-- Studies, their trials, checkpoints and operations (SQLite).
-- seed holds the u64 bit pattern as a signed 64-bit integer; booleans are 0/1.
-- The double columns are declared without a type (no affinity): with REAL affinity SQLite
-- stores an integral value such as -0.0 as the integer 0 and reads it back as +0.0.
CREATE TABLE studies (
    id               TEXT    NOT NULL PRIMARY KEY,
    request_id       TEXT    NOT NULL DEFAULT '',
    display_name     TEXT    NOT NULL,
    kind             TEXT    NOT NULL,
    labels           TEXT    NOT NULL DEFAULT '{}',
    state            TEXT    NOT NULL,
    seed             INTEGER NOT NULL,
    stage            TEXT    NOT NULL DEFAULT '',
    budget           INTEGER NOT NULL DEFAULT 0,
    evaluations      INTEGER NOT NULL DEFAULT 0,
    best_objective,
    resumed          INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    created_ms       INTEGER NOT NULL,
    updated_ms       INTEGER NOT NULL,
    error_code       INTEGER,
    error_message    TEXT,
    request          BLOB    NOT NULL,
    result           BLOB
);
CREATE UNIQUE INDEX studies_request_id ON studies (request_id) WHERE request_id <> '';
CREATE INDEX studies_created ON studies (created_ms, id);
CREATE INDEX studies_state ON studies (state, created_ms, id);

CREATE TABLE trials (
    study_id   TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    id         INTEGER NOT NULL,
    scope      INTEGER NOT NULL,
    phase      TEXT    NOT NULL,
    params     TEXT    NOT NULL,
    objective          NOT NULL,
    terms      TEXT    NOT NULL,
    state      TEXT    NOT NULL,
    created_ms INTEGER NOT NULL,
    PRIMARY KEY (study_id, id)
) WITHOUT ROWID;

CREATE TABLE checkpoints (
    study_id       TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    evaluations    INTEGER NOT NULL,
    best_objective,
    at_ms          INTEGER NOT NULL
);
CREATE INDEX checkpoints_study ON checkpoints (study_id, evaluations);

CREATE TABLE operations (
    name       TEXT    NOT NULL PRIMARY KEY,
    study_id   TEXT    NOT NULL UNIQUE REFERENCES studies (id) ON DELETE CASCADE,
    done       INTEGER NOT NULL DEFAULT 0,
    created_ms INTEGER NOT NULL,
    updated_ms INTEGER NOT NULL
);
