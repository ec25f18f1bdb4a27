-- Reviews and revisions (issue 7). Revision 1 of a job is `jobs.plan` as the pipeline wrote it and
-- has no row here; every reviewer edit adds a revision >= 2 whose `parent` is the revision it was
-- made from. Rows are only ever inserted: an earlier revision never changes.

CREATE TABLE plan_revisions (
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    revision   INTEGER NOT NULL CHECK (revision >= 2),
    parent     INTEGER NOT NULL CHECK (parent >= 1 AND parent < revision),
    plan       TEXT NOT NULL,
    author     TEXT NOT NULL,
    comment    TEXT,
    -- The edits that turned the parent into this revision, as submitted (JSON array).
    edits      TEXT NOT NULL,
    created_at TEXT NOT NULL,
    PRIMARY KEY (job_id, revision)
);

CREATE TABLE reviews (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    id         TEXT NOT NULL UNIQUE,
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    revision   INTEGER NOT NULL CHECK (revision >= 1),
    decision   TEXT NOT NULL CHECK (decision IN ('approve', 'reject')),
    reviewer   TEXT NOT NULL,
    comment    TEXT,
    created_at TEXT NOT NULL
);
-- A revision's status is its latest review: this index answers that and the job's history.
CREATE INDEX reviews_by_revision ON reviews (job_id, revision, seq);
