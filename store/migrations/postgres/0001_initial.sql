-- Studies, their trials, checkpoints and operations (PostgreSQL).
-- seed holds the u64 bit pattern as a signed 64-bit integer.
CREATE TABLE studies (
    id               TEXT             NOT NULL PRIMARY KEY,
    request_id       TEXT             NOT NULL DEFAULT '',
    display_name     TEXT             NOT NULL,
    kind             TEXT             NOT NULL,
    labels           TEXT             NOT NULL DEFAULT '{}',
    state            TEXT             NOT NULL,
    seed             BIGINT           NOT NULL,
    stage            TEXT             NOT NULL DEFAULT '',
    budget           BIGINT           NOT NULL DEFAULT 0,
    evaluations      BIGINT           NOT NULL DEFAULT 0,
    best_objective   DOUBLE PRECISION,
    resumed          BIGINT           NOT NULL DEFAULT 0,
    cancel_requested BOOLEAN          NOT NULL DEFAULT FALSE,
    created_ms       BIGINT           NOT NULL,
    updated_ms       BIGINT           NOT NULL,
    error_code       BIGINT,
    error_message    TEXT,
    request          BYTEA            NOT NULL,
    result           BYTEA
);
CREATE UNIQUE INDEX studies_request_id ON studies (request_id) WHERE request_id <> '';
CREATE INDEX studies_created ON studies (created_ms, id);
CREATE INDEX studies_state ON studies (state, created_ms, id);

CREATE TABLE trials (
    study_id   TEXT             NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    id         BIGINT           NOT NULL,
    scope      BIGINT           NOT NULL,
    phase      TEXT             NOT NULL,
    params     TEXT             NOT NULL,
    objective  DOUBLE PRECISION NOT NULL,
    terms      TEXT             NOT NULL,
    state      TEXT             NOT NULL,
    created_ms BIGINT           NOT NULL,
    PRIMARY KEY (study_id, id)
);

CREATE TABLE checkpoints (
    study_id       TEXT             NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    evaluations    BIGINT           NOT NULL,
    best_objective DOUBLE PRECISION,
    at_ms          BIGINT           NOT NULL
);
CREATE INDEX checkpoints_study ON checkpoints (study_id, evaluations);

CREATE TABLE operations (
    name       TEXT    NOT NULL PRIMARY KEY,
    study_id   TEXT    NOT NULL UNIQUE REFERENCES studies (id) ON DELETE CASCADE,
    done       BOOLEAN NOT NULL DEFAULT FALSE,
    created_ms BIGINT  NOT NULL,
    updated_ms BIGINT  NOT NULL
);
