-- Label filters in SQL (one row per label, filled from the studies' JSON labels),
-- objective-ordered trial listing from an index, and the convergence curve kept as it grows.
CREATE TABLE study_labels (
    study_id TEXT NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    key      TEXT NOT NULL,
    value    TEXT NOT NULL,
    PRIMARY KEY (study_id, key)
) WITHOUT ROWID;
CREATE INDEX study_labels_pair ON study_labels (key, value, study_id);
INSERT INTO study_labels (study_id, key, value)
    SELECT s.id, j.key, j.value FROM studies s, json_each(s.labels) j;

CREATE INDEX trials_objective ON trials (study_id, objective, id);

-- The running best's improvements, one row each, recorded with every batch (the convergence
-- curve without scanning a study's trials), filled here for the studies 0001 recorded.
CREATE TABLE improvements (
    study_id       TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    evaluation     INTEGER NOT NULL,
    best_objective         NOT NULL,
    PRIMARY KEY (study_id, evaluation)
) WITHOUT ROWID;
INSERT INTO improvements (study_id, evaluation, best_objective)
    SELECT study_id, id, objective FROM (
        SELECT study_id, id, objective,
            MIN(CASE WHEN objective < 9e999 AND objective > -9e999 THEN objective END)
                OVER (PARTITION BY study_id ORDER BY id ROWS BETWEEN UNBOUNDED PRECEDING AND 1 PRECEDING) AS before
        FROM trials
    ) AS running
    WHERE objective < 9e999 AND objective > -9e999 AND (before IS NULL OR objective < before);
