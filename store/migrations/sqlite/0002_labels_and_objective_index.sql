-- Label filters in SQL (one row per label, filled from the studies' JSON labels) and
-- objective-ordered trial listing from an index.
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
