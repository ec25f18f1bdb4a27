//! The review panel's words and links: why a revision cannot be edited, revision labels, the
//! review history and its times, the export links and the small parsers of the panel's fields
//! and of the download's file name.

use crate::api::{Review, RevisionSummary};

/// Why the revision on screen cannot be edited, if it cannot.
pub fn edit_blocked(revision: &RevisionSummary) -> Option<String> {
    revision.is_approved().then(|| {
        format!(
            "Revision {} is approved, and an approved plan never changes. To change it, reject it \
             first, or edit a revision that is not approved.",
            revision.revision
        )
    })
}

/// A revision in the picker: number, where it came from, who made it, its status.
pub fn revision_label(r: &RevisionSummary) -> String {
    let origin = match (r.parent, r.author.as_deref()) {
        (None, _) => "planned".to_string(),
        (Some(p), Some(a)) if !a.is_empty() => format!("from r{p} by {a}"),
        (Some(p), _) => format!("from r{p}"),
    };
    format!("r{} · {origin} · {}", r.revision, r.status)
}

/// The revisions newest first (the server's order; sorted again so a page never depends on it).
pub fn newest_first(revisions: &mut [RevisionSummary]) {
    revisions.sort_by_key(|r| std::cmp::Reverse(r.revision));
}

/// The review history newest first, across revisions. RFC 3339 times in one zone sort as text;
/// the sort is stable, so equal times keep the server's (newest-first) order.
pub fn history(mut reviews: Vec<Review>) -> Vec<Review> {
    reviews.sort_by(|a, b| b.created_at.cmp(&a.created_at));
    reviews
}

/// An RFC 3339 time as a person reads it: `2025-01-02T03:04:05.123Z` → `2025-01-02 03:04:05 UTC`.
pub fn when(rfc3339: &str) -> String {
    let Some((date, time)) = rfc3339.split_once('T') else {
        return rfc3339.to_string();
    };
    let utc = time.ends_with('Z') || time.ends_with("+00:00");
    let clock: String = time
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == ':')
        .collect();
    if utc {
        format!("{date} {clock} UTC")
    } else {
        let zone = &time[clock.len()..];
        let zone = zone.trim_start_matches(|c: char| c == '.' || c.is_ascii_digit());
        format!("{date} {clock} {zone}").trim_end().to_string()
    }
}

/// One export format offered as a download link.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportLink {
    /// Stable name for the element (`export-csv`, `export-ros2-yaml`, …).
    pub key: &'static str,
    pub label: &'static str,
    pub href: String,
    /// csv, ros2 and rlbench go to a robot, so the server wants an approved revision for them.
    pub robot_facing: bool,
    pub enabled: bool,
}

/// The choices the export panel offers besides the format.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    pub samples: u32,
    pub correlated: bool,
    pub allow_unapproved: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            samples: 100,
            correlated: false,
            allow_unapproved: false,
        }
    }
}

/// Percent-encodes a path segment or query value (ids are plain today; a future id scheme must
/// not break the links).
pub fn encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                char::from(b).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// The export links of revision `revision` of job `job_id`.
pub fn export_links(
    job_id: &str,
    revision: u32,
    approved: bool,
    options: ExportOptions,
) -> Vec<ExportLink> {
    let formats: [(&str, &str, &str, bool); 6] = [
        ("json", "JSON (plan)", "format=json", false),
        ("csv", "CSV (waypoints)", "format=csv", true),
        (
            "ros2-json",
            "ROS 2 (JSON)",
            "format=ros2&encoding=json",
            true,
        ),
        (
            "ros2-yaml",
            "ROS 2 (YAML)",
            "format=ros2&encoding=yaml",
            true,
        ),
        ("rlbench", "RLBench", "format=rlbench", true),
        ("npz", "NumPy samples (npz)", "format=npz", false),
    ];
    let base = format!("/api/jobs/{}/export", encode(job_id));
    formats
        .into_iter()
        .map(|(key, label, query, robot_facing)| {
            let mut q = query.to_string();
            if key == "npz" {
                q.push_str(&format!(
                    "&samples={}&correlated={}",
                    options.samples, options.correlated
                ));
            }
            q.push_str(&format!("&revision={revision}"));
            let gated = robot_facing && !approved;
            if gated && options.allow_unapproved {
                q.push_str("&allow_unapproved=true");
            }
            ExportLink {
                key,
                label,
                href: format!("{base}?{q}"),
                robot_facing,
                enabled: !gated || options.allow_unapproved,
            }
        })
        .collect()
}

/// The npz sample count from its field: a whole number from 1 up.
pub fn parse_samples(text: &str) -> Result<u32, String> {
    text.trim()
        .parse::<u32>()
        .ok()
        .filter(|n| *n >= 1)
        .ok_or_else(|| "The number of samples must be a whole number from 1 up.".into())
}

/// The file name a `Content-Disposition: attachment; filename="…"` header gives, if any.
pub fn attachment_name(header: &str) -> Option<String> {
    header.split(';').find_map(|part| {
        let (key, value) = part.trim().split_once('=')?;
        if !key.trim().eq_ignore_ascii_case("filename") {
            return None;
        }
        let name = value.trim().trim_matches('"');
        // Only a plain name: a path from a header is never followed.
        let name = name.rsplit(['/', '\\']).next().unwrap_or_default();
        (!name.is_empty()).then(|| name.to_string())
    })
}

/// The revision a review route names: `#/jobs/{id}/revisions/{n}`.
pub fn revision_in_route(route: &[String]) -> Option<u32> {
    match route {
        [_, _, r, n, ..] if r == "revisions" => n.parse().ok(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use crate::api::{Review, RevisionSummary};
    use crate::review::*;

    fn summary(
        revision: u32,
        parent: Option<u32>,
        author: Option<&str>,
        status: &str,
    ) -> RevisionSummary {
        RevisionSummary {
            revision,
            parent,
            author: author.map(String::from),
            comment: None,
            edits: vec![],
            status: status.into(),
            created_at: String::new(),
            latest_review: None,
        }
    }

    #[test]
    fn revisions_are_labelled_and_approved_ones_are_not_editable() {
        let r1 = summary(1, None, None, "approved");
        let r2 = summary(2, Some(1), Some("ana"), "pending");
        let r3 = summary(3, Some(1), None, "rejected");
        assert_eq!(revision_label(&r1), "r1 · planned · approved");
        assert_eq!(revision_label(&r2), "r2 · from r1 by ana · pending");
        assert_eq!(revision_label(&r3), "r3 · from r1 · rejected");
        assert!(edit_blocked(&r1).expect("blocked").contains("approved"));
        assert_eq!(edit_blocked(&r2), None);
        assert_eq!(edit_blocked(&r3), None);
        let mut list = vec![r1, r3, r2];
        newest_first(&mut list);
        let order: Vec<u32> = list.iter().map(|r| r.revision).collect();
        assert_eq!(order, [3, 2, 1]);
    }

    #[test]
    fn history_is_newest_first_and_times_read_plainly() {
        let review = |id: &str, at: &str| Review {
            id: id.into(),
            created_at: at.into(),
            ..Review::default()
        };
        let sorted = history(vec![
            review("a", "2025-01-02T10:00:00Z"),
            review("b", "2025-01-03T09:00:00Z"),
            review("c", "2025-01-01T23:00:00Z"),
        ]);
        let ids: Vec<&str> = sorted.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(ids, ["b", "a", "c"]);
        assert_eq!(
            when("2025-01-02T03:04:05.123456Z"),
            "2025-01-02 03:04:05 UTC"
        );
        assert_eq!(when("2025-01-02T03:04:05+00:00"), "2025-01-02 03:04:05 UTC");
        assert_eq!(
            when("2025-01-02T03:04:05+02:00"),
            "2025-01-02 03:04:05 +02:00"
        );
        assert_eq!(when("yesterday"), "yesterday");
    }

    #[test]
    fn export_links_name_the_revision_and_gate_robot_formats() {
        let links = export_links("job 1", 3, false, ExportOptions::default());
        let keys: Vec<&str> = links.iter().map(|l| l.key).collect();
        assert_eq!(
            keys,
            ["json", "csv", "ros2-json", "ros2-yaml", "rlbench", "npz"]
        );
        let by = |links: &[ExportLink], key: &str| {
            links
                .iter()
                .find(|l| l.key == key)
                .cloned()
                .expect("the link")
        };
        assert_eq!(
            by(&links, "json").href,
            "/api/jobs/job%201/export?format=json&revision=3"
        );
        assert!(by(&links, "json").enabled && by(&links, "npz").enabled);
        assert_eq!(
            by(&links, "npz").href,
            "/api/jobs/job%201/export?format=npz&samples=100&correlated=false&revision=3"
        );
        for key in ["csv", "ros2-json", "ros2-yaml", "rlbench"] {
            let l = by(&links, key);
            assert!(l.robot_facing && !l.enabled, "{key} waits for approval");
        }
        assert_eq!(
            by(&links, "ros2-yaml").href,
            "/api/jobs/job%201/export?format=ros2&encoding=yaml&revision=3"
        );

        // "Export unapproved anyway" opens them and says so in the request.
        let anyway = ExportOptions {
            allow_unapproved: true,
            samples: 7,
            correlated: true,
        };
        let links = export_links("j", 3, false, anyway);
        let csv = by(&links, "csv");
        assert!(csv.enabled);
        assert_eq!(
            csv.href,
            "/api/jobs/j/export?format=csv&revision=3&allow_unapproved=true"
        );
        assert_eq!(
            by(&links, "npz").href,
            "/api/jobs/j/export?format=npz&samples=7&correlated=true&revision=3"
        );

        // An approved revision needs no such flag.
        let links = export_links("j", 2, true, anyway);
        assert!(links.iter().all(|l| l.enabled));
        assert_eq!(
            by(&links, "rlbench").href,
            "/api/jobs/j/export?format=rlbench&revision=2"
        );
    }

    #[test]
    fn small_parsers_take_only_what_they_should() {
        assert_eq!(parse_samples(" 250 "), Ok(250));
        assert!(parse_samples("0").is_err() && parse_samples("-3").is_err());
        assert!(parse_samples("1.5").is_err());
        assert_eq!(
            attachment_name(r#"attachment; filename="j1-r2.csv""#).as_deref(),
            Some("j1-r2.csv")
        );
        assert_eq!(
            attachment_name("attachment; filename=plan.json").as_deref(),
            Some("plan.json")
        );
        assert_eq!(
            attachment_name(r#"attachment; filename="../../etc/passwd""#).as_deref(),
            Some("passwd")
        );
        assert_eq!(attachment_name("attachment"), None);
        let route = |s: &str| s.split('/').map(String::from).collect::<Vec<_>>();
        assert_eq!(revision_in_route(&route("jobs/j1/revisions/4")), Some(4));
        assert_eq!(revision_in_route(&route("jobs/j1")), None);
        assert_eq!(revision_in_route(&route("jobs/j1/revisions/x")), None);
    }
}
