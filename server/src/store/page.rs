//! Lists go newest first, a page at a time; a cursor is the last `seq` seen, made opaque.

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use rusqlite::{Connection, params};

use crate::error::{AppError, AppResult};

// ---- pagination --------------------------------------------------------------------------------

pub const DEFAULT_LIMIT: u32 = 20;
pub const MAX_LIMIT: u32 = 100;

/// Lists go newest first; a cursor is the last `seq` seen, made opaque.
pub fn encode_cursor(seq: i64) -> String {
    URL_SAFE_NO_PAD.encode(format!("v1:{seq}"))
}

pub fn decode_cursor(cursor: &str) -> AppResult<i64> {
    let bad = || {
        AppError::bad_request(
            Some("cursor".into()),
            "`cursor` is not one this server gave out; pass `next_cursor` from the previous page unchanged",
        )
    };
    let bytes = URL_SAFE_NO_PAD.decode(cursor).map_err(|_| bad())?;
    let text = String::from_utf8(bytes).map_err(|_| bad())?;
    text.strip_prefix("v1:")
        .and_then(|s| s.parse::<i64>().ok())
        .ok_or_else(bad)
}

pub fn check_limit(limit: Option<u32>) -> AppResult<u32> {
    match limit {
        None => Ok(DEFAULT_LIMIT),
        Some(l) if (1..=MAX_LIMIT).contains(&l) => Ok(l),
        Some(l) => Err(AppError::bad_request(
            Some("limit".into()),
            format!("`limit` must be between 1 and {MAX_LIMIT}, got {l}"),
        )),
    }
}

/// One page of `table`, newest first, before cursor position `before`: rows are read by `read`
/// (whose first column is `seq`) and turned into API values by `parse`.
pub(super) fn newest_first<R, T>(
    c: &Connection,
    columns: &str,
    table: &str,
    limit: u32,
    before: Option<i64>,
    read: impl FnMut(&rusqlite::Row<'_>) -> rusqlite::Result<R>,
    parse: impl FnMut(R) -> AppResult<(i64, T)>,
) -> AppResult<(Vec<T>, Option<String>)> {
    let mut stmt = c.prepare(&format!(
        "SELECT {columns} FROM {table} WHERE seq < ?1 ORDER BY seq DESC LIMIT ?2"
    ))?;
    let rows = stmt
        .query_map(params![before.unwrap_or(i64::MAX), limit + 1], read)?
        .collect::<Result<Vec<_>, _>>()?;
    let rows = rows.into_iter().map(parse).collect::<AppResult<Vec<_>>>()?;
    Ok(page(rows, limit))
}

pub(super) fn page<T>(mut rows: Vec<(i64, T)>, limit: u32) -> (Vec<T>, Option<String>) {
    let more = rows.len() > limit as usize;
    rows.truncate(limit as usize);
    let next = if more {
        rows.last().map(|(seq, _)| encode_cursor(*seq))
    } else {
        None
    };
    (rows.into_iter().map(|(_, t)| t).collect(), next)
}
