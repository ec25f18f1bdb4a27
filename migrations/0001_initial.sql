-- CrossInstruct schema, version 1. Timestamps are RFC 3339 text (UTC); lease and scheduling times
-- are integer milliseconds since the Unix epoch because the worker compares them.

CREATE TABLE images (
    seq          INTEGER PRIMARY KEY AUTOINCREMENT,
    id           TEXT NOT NULL UNIQUE,
    -- Stored once per content: a second upload of the same bytes returns the first row.
    sha256       TEXT NOT NULL UNIQUE,
    content_type TEXT NOT NULL CHECK (content_type IN ('image/png', 'image/jpeg')),
    width        INTEGER NOT NULL CHECK (width > 0),
    height       INTEGER NOT NULL CHECK (height > 0),
    size_bytes   INTEGER NOT NULL,
    bytes        BLOB NOT NULL,
    created_at   TEXT NOT NULL
);

CREATE TABLE instructions (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    id         TEXT NOT NULL UNIQUE,
    title      TEXT NOT NULL,
    image_id   TEXT NOT NULL REFERENCES images (id),
    -- {"strokes": [...], "texts": [...]} as validated on the way in.
    sketch     TEXT NOT NULL,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL
);

CREATE TABLE scenes (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    id         TEXT NOT NULL UNIQUE,
    name       TEXT NOT NULL,
    -- [{"image_id": ..., "camera": {...}}, ...]
    views      TEXT NOT NULL,
    workspace  TEXT,
    created_at TEXT NOT NULL
);

CREATE TABLE scene_images (
    scene_id TEXT NOT NULL REFERENCES scenes (id) ON DELETE CASCADE,
    position INTEGER NOT NULL,
    image_id TEXT NOT NULL REFERENCES images (id),
    PRIMARY KEY (scene_id, position)
);

CREATE TABLE jobs (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT NOT NULL UNIQUE,
    status           TEXT NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    mode             TEXT NOT NULL,
    scene_id         TEXT NOT NULL,
    -- Everything the job needs, copied at submission, so later edits or deletes of the
    -- instructions and scene never change a result.
    snapshot         TEXT NOT NULL,
    stage            TEXT,
    progress         REAL NOT NULL DEFAULT 0,
    message          TEXT,
    error            TEXT,
    attempts         INTEGER NOT NULL DEFAULT 0,
    max_attempts     INTEGER NOT NULL,
    run_after_ms     INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    plan             TEXT,
    -- How many times this job reached `succeeded`. The completion update is fenced by the lease,
    -- so this must never exceed 1; the restart test checks it.
    completions      INTEGER NOT NULL DEFAULT 0,
    created_at       TEXT NOT NULL,
    updated_at       TEXT NOT NULL,
    started_at       TEXT,
    finished_at      TEXT
);
CREATE INDEX jobs_claim ON jobs (status, run_after_ms, seq);

-- Which instructions a job was submitted with (by id; the content is in jobs.snapshot). No
-- foreign key: a finished job keeps its row when the instruction is deleted.
CREATE TABLE job_instructions (
    job_id         TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    position       INTEGER NOT NULL,
    instruction_id TEXT NOT NULL,
    PRIMARY KEY (job_id, position)
);
CREATE INDEX job_instructions_by_instruction ON job_instructions (instruction_id);
CREATE INDEX jobs_by_scene ON jobs (scene_id, status);

-- One row per claim of a job by a worker, with how it ended ('interrupted' when the server
-- stopped or died under it).
CREATE TABLE job_attempts (
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    attempt     INTEGER NOT NULL,
    worker      TEXT NOT NULL,
    started_at  TEXT NOT NULL,
    finished_at TEXT,
    outcome     TEXT,
    error       TEXT,
    PRIMARY KEY (job_id, attempt)
);

-- The SSE log: ids are global and increasing, so `Last-Event-ID` resumes exactly.
CREATE TABLE job_events (
    id         INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    kind       TEXT NOT NULL,
    data       TEXT NOT NULL,
    created_at TEXT NOT NULL
);
CREATE INDEX job_events_by_job ON job_events (job_id, id);

CREATE TABLE idempotency_keys (
    key         TEXT PRIMARY KEY,
    body_sha256 TEXT NOT NULL,
    job_id      TEXT NOT NULL REFERENCES jobs (id),
    created_at  TEXT NOT NULL
);
