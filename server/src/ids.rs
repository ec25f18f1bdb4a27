//! Typed ids: a job id cannot be passed where a scene id is meant. Each wraps the text the API
//! shows (`job_0190…`), is made by the store (a prefix and a time-ordered UUID), and is taken
//! as-is from a path or a body: an id that names nothing is a 404 (or, inside a body, a 422 that
//! names the field), exactly as an unknown well-formed id is, so no format check is needed here.

use std::fmt;

use rusqlite::types::{FromSql, FromSqlResult, ToSql, ToSqlOutput, ValueRef};
use serde::{Deserialize, Serialize};

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident, $prefix:literal) => {
        $(#[$doc])*
        #[derive(Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(String);

        impl $name {
            /// A new, unique id with this kind's prefix, ordered by creation time.
            pub fn generate() -> Self {
                $name(format!("{}_{}", $prefix, uuid::Uuid::now_v7().simple()))
            }

            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl From<String> for $name {
            fn from(text: String) -> Self {
                $name(text)
            }
        }

        impl From<&str> for $name {
            fn from(text: &str) -> Self {
                $name(text.to_string())
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> String {
                id.0
            }
        }

        /// As the text it wraps, so messages and logs read `"job_…"`, not `JobId("job_…")`.
        impl fmt::Debug for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                fmt::Debug::fmt(&self.0, f)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl std::ops::Deref for $name {
            type Target = str;
            fn deref(&self) -> &str {
                &self.0
            }
        }

        impl ToSql for $name {
            fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
                Ok(ToSqlOutput::from(self.0.as_str()))
            }
        }

        impl FromSql for $name {
            fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
                Ok($name(value.as_str()?.to_string()))
            }
        }
    };
}

id_type!(
    /// An uploaded image (`img_…`).
    ImageId,
    "img"
);
id_type!(
    /// An instruction: an image with a sketch (`ins_…`).
    InstructionId,
    "ins"
);
id_type!(
    /// A scene: calibrated views (`scn_…`).
    SceneId,
    "scn"
);
id_type!(
    /// A planning job (`job_…`).
    JobId,
    "job"
);
id_type!(
    /// A review decision (`rvw_…`).
    ReviewId,
    "rvw"
);
