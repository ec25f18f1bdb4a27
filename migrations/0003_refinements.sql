-- Refinements (issue 15): TD3+BC runs in the simulator, seeded by a job's plan. A job's
-- refinements are numbered 1, 2, … in submission order. What a finished run produced (report,
-- policy, dataset) is written in the same transaction that marks it succeeded, so a failed,
-- cancelled or interrupted run never leaves part of a result behind.

CREATE TABLE refinements (
    job_id           TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    n                INTEGER NOT NULL CHECK (n >= 1),
    seq              INTEGER NOT NULL UNIQUE,
    status           TEXT NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    -- The request with every default filled in (task, seeds, budget), as the run used it.
    settings         TEXT NOT NULL,
    progress         REAL NOT NULL DEFAULT 0,
    message          TEXT,
    error            TEXT,
    -- Learning-curve points so far (JSON array), appended as evaluations finish.
    curve            TEXT NOT NULL DEFAULT '[]',
    report           TEXT,
    policy           BLOB,
    dataset          BLOB,
    attempts         INTEGER NOT NULL DEFAULT 0,
    max_attempts     INTEGER NOT NULL,
    runner           TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    created_at       TEXT NOT NULL,
    updated_at       TEXT NOT NULL,
    started_at       TEXT,
    finished_at      TEXT,
    PRIMARY KEY (job_id, n),
    CHECK ((status = 'succeeded') = (report IS NOT NULL AND policy IS NOT NULL))
);
CREATE INDEX refinements_claim ON refinements (status, seq);

-- The refinement's SSE log; ids are global and increasing, so `Last-Event-ID` resumes exactly.
CREATE TABLE refinement_events (
    id         INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id     TEXT NOT NULL,
    n          INTEGER NOT NULL,
    kind       TEXT NOT NULL,
    data       TEXT NOT NULL,
    created_at TEXT NOT NULL,
    FOREIGN KEY (job_id, n) REFERENCES refinements (job_id, n) ON DELETE CASCADE
);
CREATE INDEX refinement_events_by_run ON refinement_events (job_id, n, id);
