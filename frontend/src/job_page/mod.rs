//! The job page's state (route `#/jobs/{id}`) and the one reducer that changes it, free of any
//! browser API so it is tested natively. [`JobPageModel`] holds what the page shows: the job and
//! its progress, the size of each view's image, every revision and the one on screen with its
//! plan, the time step, edit mode with the pending edits and the drag in progress, the review
//! history and the export options. [`JobPageModel::apply`] takes an [`Event`] (a server answer,
//! a stream event or a user action) and says in an [`Outcome`] what came of it.
//!
//! The web layer (`web::job`) keeps only DOM handles: it turns what happens into events, applies
//! them and draws the model. The wording and rows it draws come from [`wording`]; hit-testing,
//! the edits themselves and the export links from [`crate::review`].

pub mod refinement;
pub mod wording;

use crossinstruct_core::plan::Plan;

use crate::api::{Edit, Job, JobEvent, Review, Revision, RevisionSummary, Scene};
use crate::review::{
    Edits, ExportOptions, Fit, HIT_RADIUS_PX, Target, edit_blocked, gripper_edit, hit_test,
    newest_first, parse_samples, steps,
};

/// A pointer that moved less than this (CSS pixels) between press and release clicked; it did
/// not drag, so nothing changes.
pub const CLICK_SLOP_PX: f64 = 3.0;

/// A marker being dragged.
#[derive(Debug, Clone, PartialEq)]
pub struct Drag {
    pub view: usize,
    pub target: Target,
    pub pointer: i32,
    /// Where the pointer went down (CSS pixels on the canvas).
    pub start: [f64; 2],
    /// Where the grabbed marker was then (image pixels).
    pub origin: [f64; 2],
    /// The edits before the drag: each move rebuilds from them, and a click restores them.
    pub before: Edits,
    pub moved: bool,
}

/// Something that happened to the job page: what the server answered, what its event stream
/// said, or what the user did.
#[derive(Debug, Clone)]
pub enum Event {
    /// The page opened job `job_id`: everything starts afresh (the generation goes on).
    Opened { job_id: String },
    /// The page was left (or is about to open another job): loads and streams started before
    /// are stale from now on, and unsaved edits go (the router asked first).
    Left,
    /// The job as the server has it (a read, a poll, the answer to cancel).
    JobRead(Job),
    /// A `status` (`status: true`) or `progress` event of the job's stream.
    Progress { event: JobEvent, status: bool },
    /// The plan's scene, with each view's image size in pixels where its image loaded.
    SceneRead {
        scene: Scene,
        image_sizes: Vec<Option<(u32, u32)>>,
    },
    /// Every revision of the job (in any order).
    RevisionsListed(Vec<RevisionSummary>),
    /// A revision and its plan, to put on screen.
    RevisionRead(Revision),
    /// The whole review history (in any order).
    ReviewsListed(Vec<Review>),
    /// A review was recorded (and the revision list re-read): an approval ends editing.
    ReviewRecorded,
    /// The time slider moved to this step (0-based).
    StepChosen(usize),
    /// Edit / Stop editing was pressed (after the user agreed to lose pending edits).
    EditingToggled,
    /// Discard was pressed.
    EditsDiscarded,
    /// The pending edit at this index was removed.
    EditRemoved(usize),
    /// The gripper form was sent: steps as typed (1-based), and the state asked for.
    GripperSet {
        from: String,
        to: String,
        closed: bool,
    },
    /// A primary pointer went down on a view.
    PointerDown(Pointer),
    /// A pointer moved over a view.
    PointerMoved(Pointer),
    /// A pointer went up (`cancelled`: the browser took it away).
    PointerUp { pointer: i32, cancelled: bool },
    /// "Export unapproved anyway" was ticked or unticked.
    ExportAnyway(bool),
    /// "Correlated samples" was ticked or unticked.
    ExportCorrelated(bool),
    /// The npz sample count field now reads this.
    ExportSamples(String),
}

/// A pointer on one view's canvas, as [`Event::PointerDown`] and [`Event::PointerMoved`] say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pointer {
    pub view: usize,
    /// The pointer's id (a drag follows one pointer).
    pub id: i32,
    /// Where it is, CSS pixels from the canvas's top-left corner.
    pub at: [f64; 2],
    /// The view's image on its canvas as laid out now.
    pub fit: Fit,
    /// How many steps on either side follow a dragged trajectory step.
    pub spread: usize,
}

/// What came of an [`Event`].
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Nothing changed.
    Unchanged,
    /// The state changed: draw what depends on it.
    Changed,
    /// A revision is on screen; `frame_3d` when it is this job's first, so the 3D view frames
    /// it (switching revisions keeps the reviewer's camera).
    Shown { frame_3d: bool },
    /// Refused, with the sentence to show; the state is unchanged.
    Refused(String),
    /// A pointer hovers in edit mode: over a marker a press would grab (true) or not.
    Hover(bool),
}

/// The job page's state. It changes only through [`JobPageModel::apply`].
#[derive(Debug, Clone, Default)]
pub struct JobPageModel {
    job_id: String,
    job: Option<Job>,
    scene: Option<Scene>,
    /// Revision `shown`'s plan.
    plan: Option<Plan>,
    /// Every revision, newest first.
    revisions: Vec<RevisionSummary>,
    /// The revision on screen.
    shown: Option<RevisionSummary>,
    /// Every review of every revision, newest first.
    reviews: Vec<Review>,
    /// Each view's image size in pixels (the space keypoints and trajectories live in).
    sizes: Vec<(f64, f64)>,
    step: usize,
    editing: bool,
    edits: Edits,
    drag: Option<Drag>,
    export: ExportOptions,
    samples_error: Option<String>,
    /// Whether the 3D view was framed for this job.
    framed: bool,
    /// Bumped whenever the page is left, so a stale poll loop or load stops.
    generation: u32,
}

impl JobPageModel {
    pub fn job_id(&self) -> &str {
        &self.job_id
    }

    pub fn job(&self) -> Option<&Job> {
        self.job.as_ref()
    }

    pub fn scene(&self) -> Option<&Scene> {
        self.scene.as_ref()
    }

    /// The plan of the revision on screen.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// Every revision, newest first.
    pub fn revisions(&self) -> &[RevisionSummary] {
        &self.revisions
    }

    /// The newest revision's number.
    pub fn latest_revision(&self) -> Option<u32> {
        self.revisions.first().map(|r| r.revision)
    }

    /// The revision on screen.
    pub fn shown(&self) -> Option<&RevisionSummary> {
        self.shown.as_ref()
    }

    /// The review history, newest first.
    pub fn reviews(&self) -> &[Review] {
        &self.reviews
    }

    pub fn step(&self) -> usize {
        self.step
    }

    pub fn editing(&self) -> bool {
        self.editing
    }

    /// The edits not saved as a revision yet.
    pub fn edits(&self) -> &Edits {
        &self.edits
    }

    pub fn drag(&self) -> Option<&Drag> {
        self.drag.as_ref()
    }

    pub fn export(&self) -> ExportOptions {
        self.export
    }

    /// Why the npz sample count typed is not one, if it is not.
    pub fn samples_error(&self) -> Option<&str> {
        self.samples_error.as_deref()
    }

    /// Changes whenever the page is left: a load started at another generation is stale.
    pub fn generation(&self) -> u32 {
        self.generation
    }

    pub fn is_current(&self, generation: u32) -> bool {
        self.generation == generation
    }

    /// Whether leaving would lose edits not saved as a revision.
    pub fn has_pending_edits(&self) -> bool {
        !self.edits.is_empty()
    }

    /// The fit of view `view`'s image on its canvas of `width × height` CSS pixels (the
    /// canvas's own size while the image's is not known).
    pub fn fit(&self, view: usize, width: f64, height: f64) -> Fit {
        let (iw, ih) = self.sizes.get(view).copied().unwrap_or((width, height));
        Fit::new(width, height, iw, ih)
    }

    /// The marker of `view` under `at` (CSS pixels), where markers are drawn now.
    pub fn grab(&self, view: usize, fit: Fit, at: [f64; 2]) -> Option<Target> {
        let plan = self.plan.as_ref()?;
        hit_test(
            &self.edits.keypoints_in(plan, view),
            &self.edits.trajectory(plan, view),
            fit.to_image(at),
            fit.image_radius(HIT_RADIUS_PX),
        )
    }

    /// The question to ask before Stop editing throws pending edits away, if any would go.
    pub fn confirm_stop_editing(&self) -> Option<String> {
        let pending = self.edits.len();
        (self.editing && pending > 0)
            .then(|| format!("Stop editing and discard {pending} unsaved edit(s)?"))
    }

    /// The question to ask before showing revision `n` throws pending edits away, if any would.
    pub fn confirm_switch(&self, n: u32) -> Option<String> {
        let pending = self.edits.len();
        (pending > 0)
            .then(|| format!("Discard your {pending} unsaved edit(s) and show revision {n}?"))
    }

    /// The question to ask before approving revision `revision` strands pending edits (an
    /// approved revision cannot be edited), if there are any.
    pub fn confirm_approve(&self, decision: &str, revision: u32) -> Option<String> {
        let pending = self.edits.len();
        (decision == "approve" && pending > 0).then(|| {
            format!(
                "Approve revision {revision} without your {pending} unsaved edit(s)? They will be \
                 discarded; save them as a new revision to keep them."
            )
        })
    }

    /// Applies `event` and says what came of it.
    pub fn apply(&mut self, event: Event) -> Outcome {
        match event {
            Event::Opened { job_id } => self.changed(|m| {
                *m = JobPageModel {
                    job_id,
                    generation: m.generation,
                    ..JobPageModel::default()
                }
            }),
            Event::Left => self.changed(|m| {
                m.generation = m.generation.wrapping_add(1);
                m.stop_dragging_and_clear();
            }),
            Event::JobRead(job) => self.changed(|m| m.job = Some(job)),
            Event::Progress { event, status } => self.progress(&event, status),
            Event::SceneRead { scene, image_sizes } => {
                self.changed(|m| m.scene_read(scene, &image_sizes))
            }
            Event::RevisionsListed(all) => self.changed(|m| m.revisions_listed(all)),
            Event::RevisionRead(revision) => self.show_revision(revision),
            Event::ReviewsListed(all) => self.changed(|m| m.reviews = crate::review::history(all)),
            Event::ReviewRecorded => self.changed(|m| {
                if m.shown.as_ref().and_then(edit_blocked).is_some() {
                    m.editing = false;
                    m.stop_dragging_and_clear();
                }
            }),
            Event::StepChosen(step) => self.changed(|m| m.step = step),
            Event::EditingToggled => self.changed(|m| {
                let blocked = m.shown.as_ref().and_then(edit_blocked).is_some();
                m.editing = !m.editing && !blocked;
                m.stop_dragging_and_clear();
            }),
            Event::EditsDiscarded => self.changed(|m| m.edits.clear()),
            Event::EditRemoved(i) => self.changed(|m| m.edits.remove(i)),
            Event::GripperSet { from, to, closed } => {
                let n = self.plan.as_ref().map(steps).unwrap_or(0);
                match gripper_edit(&from, &to, closed, n).and_then(|e| self.edits.push(e)) {
                    Ok(()) => Outcome::Changed,
                    Err(message) => Outcome::Refused(message),
                }
            }
            Event::PointerDown(p) => self.pointer_down(p),
            Event::PointerMoved(p) => self.pointer_moved(p),
            Event::PointerUp { pointer, cancelled } => self.pointer_up(pointer, cancelled),
            Event::ExportAnyway(on) => self.changed(|m| m.export.allow_unapproved = on),
            Event::ExportCorrelated(on) => self.changed(|m| m.export.correlated = on),
            Event::ExportSamples(text) => self.changed(|m| match parse_samples(&text) {
                Ok(n) => {
                    m.export.samples = n;
                    m.samples_error = None;
                }
                Err(e) => m.samples_error = Some(e),
            }),
        }
    }

    /// Runs `f`, which always changes something.
    fn changed(&mut self, f: impl FnOnce(&mut Self)) -> Outcome {
        f(self);
        Outcome::Changed
    }

    /// Each view's image size: its image's where it loaded, else its camera's.
    fn scene_read(&mut self, scene: Scene, image_sizes: &[Option<(u32, u32)>]) {
        self.sizes = scene
            .views
            .iter()
            .zip(image_sizes.iter().chain(std::iter::repeat(&None)))
            .map(|(v, size)| match size {
                Some((w, h)) if *w > 0 => (f64::from(*w), f64::from(*h)),
                _ => (f64::from(v.camera.width), f64::from(v.camera.height)),
            })
            .collect();
        self.scene = Some(scene);
    }

    /// The revision list, newest first; the one on screen takes its fresh status from it.
    fn revisions_listed(&mut self, mut all: Vec<RevisionSummary>) {
        newest_first(&mut all);
        if let Some(shown) = &self.shown
            && let Some(fresh) = all.iter().find(|r| r.revision == shown.revision)
        {
            self.shown = Some(fresh.clone());
        }
        self.revisions = all;
    }

    fn stop_dragging_and_clear(&mut self) {
        self.edits.clear();
        self.drag = None;
    }

    /// A stream event: the job it is about changes field by field (a `status` event also
    /// says what went wrong, or that nothing did).
    fn progress(&mut self, event: &JobEvent, status: bool) -> Outcome {
        let Some(job) = self.job.as_mut() else {
            return Outcome::Unchanged;
        };
        if let Some(s) = &event.status {
            job.status = s.clone();
        }
        if event.stage.is_some() {
            job.stage = event.stage.clone();
        }
        if let Some(p) = event.progress {
            job.progress = p;
        }
        if event.message.is_some() {
            job.message = event.message.clone();
        }
        if status {
            job.error = event.error.clone();
        }
        Outcome::Changed
    }

    /// Puts `revision` on screen. Pending edits belong to the revision they were made on, so
    /// they go; so does "export unapproved anyway", said of the revision it was ticked on.
    fn show_revision(&mut self, revision: Revision) -> Outcome {
        let Revision { summary, plan } = revision;
        if let Some(r) = self
            .revisions
            .iter_mut()
            .find(|r| r.revision == summary.revision)
        {
            *r = summary.clone();
        } else {
            self.revisions.push(summary.clone());
            newest_first(&mut self.revisions);
        }
        self.step = self.step.min(steps(&plan).saturating_sub(1));
        self.stop_dragging_and_clear();
        if edit_blocked(&summary).is_some() {
            self.editing = false;
        }
        self.export.allow_unapproved = false;
        self.shown = Some(summary);
        self.plan = Some(plan);
        let first = !std::mem::replace(&mut self.framed, true);
        Outcome::Shown { frame_3d: first }
    }

    fn pointer_down(&mut self, p: Pointer) -> Outcome {
        let Pointer {
            view,
            id,
            at,
            fit,
            spread,
        } = p;
        if !self.editing || self.drag.is_some() {
            return Outcome::Unchanged;
        }
        let Some(plan) = self.plan.as_ref() else {
            return Outcome::Unchanged;
        };
        let Some(target) = self.grab(view, fit, at) else {
            return Outcome::Unchanged;
        };
        let origin = match target {
            Target::Keypoint(k) => self.edits.keypoint_uv(plan, k, view),
            Target::Step(t) => self.edits.trajectory(plan, view).get(t).copied(),
        };
        let Some(origin) = origin else {
            return Outcome::Unchanged;
        };
        // Would the drag's edit fit? (Checked now, not mid-drag.)
        let mut probe = self.edits.clone();
        if let Err(message) = probe.push(edit_for(target, view, [0.0, 0.0], spread)) {
            return Outcome::Refused(message);
        }
        self.drag = Some(Drag {
            view,
            target,
            pointer: id,
            start: at,
            origin,
            before: self.edits.clone(),
            moved: false,
        });
        Outcome::Changed
    }

    fn pointer_moved(&mut self, p: Pointer) -> Outcome {
        let Pointer {
            view,
            id,
            at,
            fit,
            spread,
        } = p;
        if !self.editing {
            return Outcome::Unchanged;
        }
        let Some(drag) = self.drag.as_mut().filter(|d| d.pointer == id) else {
            // Hovering: show what a press would grab.
            return Outcome::Hover(self.grab(view, fit, at).is_some());
        };
        let far = (at[0] - drag.start[0]).hypot(at[1] - drag.start[1]) >= CLICK_SLOP_PX;
        if !(drag.moved || far) || drag.view != view {
            return Outcome::Unchanged;
        }
        let uv = fit.dragged(drag.origin, drag.start, at);
        let mut edits = drag.before.clone();
        let fits = edits.push(edit_for(drag.target, view, uv, spread));
        debug_assert!(fits.is_ok(), "checked when the drag began");
        drag.moved = true;
        self.edits = edits;
        Outcome::Changed
    }
}

impl JobPageModel {
    /// Pointer `pointer` went up: the drag it made ends (undone if it was a click or
    /// `cancelled`).
    fn pointer_up(&mut self, pointer: i32, cancelled: bool) -> Outcome {
        let Some(drag) = self.drag.take_if(|d| d.pointer == pointer) else {
            return Outcome::Unchanged;
        };
        if cancelled || !drag.moved {
            self.edits = drag.before;
        }
        Outcome::Changed
    }
}

/// The edit that puts `target` of `view` at image pixel `uv`.
fn edit_for(target: Target, view: usize, uv: [f64; 2], spread: usize) -> Edit {
    match target {
        Target::Keypoint(keypoint) => Edit::Keypoint { keypoint, view, uv },
        Target::Step(step) => Edit::TrajectoryPoint {
            view,
            step,
            uv,
            spread,
        },
    }
}

#[cfg(test)]
mod tests;
