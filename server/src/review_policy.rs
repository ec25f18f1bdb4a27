//! The review policy: what a revision's review standing allows. An approved revision is
//! immutable (edits need a new decision first), and formats a robot executes directly need an
//! approved revision unless the caller overrides it. The store asks here inside the transaction
//! that edits, the export route before it exports; neither decides on its own.

use crate::error::AppError;
use crate::export::Format;
use crate::model::ReviewStatus;

/// Whether revision `revision` of job `job_id`, standing at `status`, may be edited into a new
/// revision.
pub fn may_edit(job_id: &str, revision: u32, status: ReviewStatus) -> Result<(), AppError> {
    if status == ReviewStatus::Approved {
        return Err(AppError::Conflict(format!(
            "revision {revision} of job {job_id} is approved, and an approved plan is immutable; \
             reject it first (POST /api/jobs/{job_id}/reviews) to edit it"
        )));
    }
    Ok(())
}

/// Whether revision `revision` of job `job_id`, standing at `status`, may be exported as
/// `format` (`allow_unapproved` is the caller's explicit override for robot formats).
pub fn may_export(
    job_id: &str,
    revision: u32,
    status: ReviewStatus,
    format: Format,
    allow_unapproved: bool,
) -> Result<(), AppError> {
    if format.is_robot_facing() && status != ReviewStatus::Approved && !allow_unapproved {
        return Err(AppError::Conflict(format!(
            "revision {revision} of job {job_id} is {}; {} is for a robot and needs an approved revision: \
             approve it (POST /api/jobs/{job_id}/reviews) or pass allow_unapproved=true",
            status.as_str(),
            format.as_str()
        )));
    }
    Ok(())
}
