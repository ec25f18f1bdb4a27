//! Choosing one place per view for a keypoint, jointly across views. A candidate in one view
//! (the *primary*) fixes a ray; the same thing must then lie on that ray's image in every other
//! view — its epipolar line — between where the ray enters and leaves the workspace, and it
//! must look the size there that its depth says. So the other views are not searched freely
//! (where a same-coloured distractor may match better) but along that segment, at that size.
//! The primary candidate whose rays find the best matches wins: the sum of its own score and
//! the other views' scores.

use crossinstruct_core::camera::{Camera, Ray};
use crossinstruct_core::domain::Workspace;
use nalgebra::{Point2, Point3};

use super::exemplar::{Candidate, Exemplar, PATTERN_WEIGHT, Prepared};

/// How much room (metres) the search leaves around the workspace box: the box bounds where the
/// hand can go, and what it acts on may stand a little beyond (a shelf's back, the hand's own
/// wrist above it), or be matched a little off its place before it is centred on its region
/// (a goal marker on the table matched a few centimetres below it).
const WORKSPACE_MARGIN: f64 = 0.1;

/// Pixels between samples along an epipolar segment.
const LINE_STEP: f64 = 3.0;
/// Pixels either side of the epipolar line searched (calibration error, a primary pixel off
/// by a little).
const LINE_BAND: f64 = 2.0;
/// A match along the line below this says the thing is not visible in that view.
pub const SEEN: f64 = 0.3;
/// Views that see a point from directions this far apart (cosine of the angle, 75°) or more
/// share no pattern worth comparing; only colours are.
const SIDEWAYS: f64 = 0.26;
/// How little a match may drop along the line for it to count as one stretch.
const PLATEAU_DROP: f64 = 0.08;
/// A stretch longer than this many times the thing's size (plus 4 px) is something larger.
const PLATEAU_FACTOR: f64 = 3.0;
/// What such a stretch costs a match; and what a find costs that is unlike the thing's own
/// region (see [`choose`]'s `penalty`).
pub const PLATEAU_PENALTY: f64 = 0.25;
/// Peaks along an epipolar segment kept for the choice: the best may be part of something
/// larger, or lack the thing's colour, which only the whole choice can tell.
const LINE_PEAKS: usize = 6;

/// Where a ray is inside the box `[min − margin, max + margin]`: its parameter range.
fn clip(
    origin: Point3<f64>,
    dir: nalgebra::Vector3<f64>,
    ws: &Workspace,
    margin: f64,
) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.05f64, 20.0f64);
    for a in 0..3 {
        let (lo, hi) = (ws.min[a] - margin, ws.max[a] + margin);
        if dir[a].abs() < 1e-12 {
            if origin[a] < lo || origin[a] > hi {
                return None;
            }
            continue;
        }
        let (mut a0, mut a1) = ((lo - origin[a]) / dir[a], (hi - origin[a]) / dir[a]);
        if a0 > a1 {
            std::mem::swap(&mut a0, &mut a1);
        }
        t0 = t0.max(a0);
        t1 = t1.min(a1);
    }
    (t0 < t1).then_some((t0, t1))
}

/// The best matches of the exemplar in view `v` along the epipolar segment of primary
/// candidate `c` (seen by `primary`), best first: the [`LINE_PEAKS`] highest peaks, each at its
/// exact place and size.
#[allow(clippy::too_many_arguments)]
pub fn along_line(
    exemplar: &Exemplar,
    cameras: &[Camera],
    views: &[&Prepared],
    primary: usize,
    c: &Candidate,
    v: usize,
    workspace: Option<&Workspace>,
    bonus: &(dyn Fn(usize, [f64; 2], f64) -> f64 + Sync),
) -> Vec<Candidate> {
    let (cp, cv) = (&cameras[primary], &cameras[v]);
    let Some(ray) = cp.unproject(Point2::new(c.uv[0], c.uv[1])) else {
        return Vec::new();
    };
    let dir = ray.direction.into_inner();
    let (t0, t1) = match workspace {
        Some(ws) => match clip(ray.origin, dir, ws, WORKSPACE_MARGIN) {
            Some(range) => range,
            None => return Vec::new(),
        },
        None => (0.1, 5.0),
    };
    let a = cv.project(&ray.at(t0));
    let b = cv.project(&ray.at(t1));
    let length = match (a, b) {
        (Some(a), Some(b)) => (b - a).norm(),
        _ => 400.0,
    };
    let n = ((length / LINE_STEP).ceil() as usize).clamp(2, 600);
    // Each sample: its best place across the line, score, size.
    let mut samples: Vec<Option<(Candidate, f64)>> = Vec::with_capacity(n);
    for i in 0..n {
        let t = t0 + (t1 - t0) * i as f64 / (n - 1) as f64;
        let x = ray.at(t);
        let (Some(q), dp, dv) = (
            cv.project(&x),
            cp.point_in_camera(&x).z,
            cv.point_in_camera(&x).z,
        ) else {
            samples.push(None);
            continue;
        };
        if dv <= 0.0 || dp <= 0.0 {
            samples.push(None);
            continue;
        }
        // The thing's size in view v: its size in the primary, times the ratio of the two
        // views' pixels per metre at its depth.
        let scale = c.scale * (cv.fx / dv) / (cp.fx / dp);
        // The pattern counts less the more the two views see the point from different sides.
        let cos = (cp.centre() - x)
            .normalize()
            .dot(&(cv.centre() - x).normalize());
        let pattern_weight = if cos < SIDEWAYS { -1.0 } else { PATTERN_WEIGHT };
        // Across the line: its direction from the neighbouring sample.
        let next = cv.project(&ray.at(t + (t1 - t0) / n as f64)).unwrap_or(q);
        let along = next - q;
        let normal = if along.norm() > 1e-9 {
            Point2::new(-along.y, along.x).coords / along.norm()
        } else {
            nalgebra::Vector2::zeros()
        };
        let mut best: Option<Candidate> = None;
        for k in [-LINE_BAND, 0.0, LINE_BAND] {
            let p = q + normal * k;
            let uv = [p.x, p.y];
            if !cv.contains(p, 0.0) {
                continue;
            }
            if let Some(s) = exemplar.score_with(views[v], uv, scale, pattern_weight) {
                let s = s + bonus(v, uv, exemplar.radius * scale);
                if best.is_none_or(|b| s > b.score) {
                    best = Some(Candidate {
                        uv,
                        score: s,
                        scale,
                        unmoved: c.unmoved,
                        centred: false,
                        foreshortened: false,
                    });
                }
            }
        }
        samples.push(best.map(|b| (b, pattern_weight)));
    }
    // A thing is where the match peaks, not where it stays high: a stretch of the line much
    // longer than the thing over which the match hardly drops is part of something larger of
    // its colours (the arm behind a red button).
    let score = |i: usize| samples[i].map_or(f64::NEG_INFINITY, |c| c.0.score);
    let mut peaks: Vec<(f64, Candidate, f64)> = Vec::new();
    for i in 0..samples.len() {
        let Some((peak, weight)) = samples[i] else {
            continue;
        };
        let is_max = (i == 0 || score(i - 1) <= peak.score)
            && (i + 1 == samples.len() || score(i + 1) <= peak.score);
        if !is_max {
            continue;
        }
        let (mut lo, mut hi) = (i, i);
        while lo > 0 && score(lo - 1) >= peak.score - PLATEAU_DROP {
            lo -= 1;
        }
        while hi + 1 < samples.len() && score(hi + 1) >= peak.score - PLATEAU_DROP {
            hi += 1;
        }
        let stretch = (hi - lo) as f64 * length / n as f64;
        let size = 2.0 * exemplar.radius * peak.scale;
        let value = if stretch > PLATEAU_FACTOR * size + 4.0 {
            peak.score - PLATEAU_PENALTY
        } else {
            peak.score
        };
        peaks.push((value, peak, weight));
    }
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
    peaks
        .into_iter()
        .take(LINE_PEAKS)
        .map(|(value, found, weight)| {
            let penalty = found.score - value;
            // Exact place and size: the best within two pixels.
            let refined = exemplar
                .refine_with(views[v], found.uv, found.scale, 2, weight)
                .map(|(uv, score, scale)| Candidate {
                    uv,
                    score: score + bonus(v, uv, exemplar.radius * scale) - penalty,
                    scale,
                    unmoved: c.unmoved,
                    centred: false,
                    foreshortened: false,
                });
            match refined {
                Some(r) if r.score > value => r,
                _ => Candidate {
                    score: value,
                    ..found
                },
            }
        })
        .collect()
}

/// Pixels (beyond the pixel noise) a view's candidate may lie off the primary candidate's
/// epipolar line and still be the same thing.
const EPIPOLAR_SLACK: f64 = 3.0;

/// Where the rays of pixel `a` of one view and pixel `b` of another come nearest (the middle of
/// their closest approach), and how far along each ray that is.
pub(super) fn meet(
    cameras: &[Camera],
    (va, a): (usize, [f64; 2]),
    (vb, b): (usize, [f64; 2]),
) -> Option<(Point3<f64>, f64, f64)> {
    let ra = cameras[va].unproject(Point2::new(a[0], a[1]))?;
    let rb = cameras[vb].unproject(Point2::new(b[0], b[1]))?;
    let (s, t) = ra.closest_approach(&rb)?;
    Some((nalgebra::center(&ra.at(s), &rb.at(t)), s, t))
}

/// Whether candidate `o` of view `v` and candidate `c` of the primary triangulate: `o` within
/// [`EPIPOLAR_SLACK`] of `c`'s epipolar line, at a point inside the workspace box.
pub(super) fn consistent(
    cameras: &[Camera],
    p: usize,
    c: &Candidate,
    v: usize,
    o: &Candidate,
    workspace: Option<&Workspace>,
) -> bool {
    let Some((x, s, t)) = meet(cameras, (p, c.uv), (v, o.uv)) else {
        return false;
    };
    if s <= 0.0 || t <= 0.0 {
        return false;
    }
    let inside = workspace.is_none_or(|ws| ws.contains([x.x, x.y, x.z], WORKSPACE_MARGIN));
    let off = |cam: &Camera, uv: [f64; 2]| {
        cam.project(&x).map_or(f64::INFINITY, |q| {
            ((q.x - uv[0]).powi(2) + (q.y - uv[1]).powi(2)).sqrt()
        })
    };
    // One thing looks as large in two views as their focal lengths over its distances say: a
    // find on the line at another size is something else there (what hides the thing, say).
    // (Not a bar's end, sized by the bar's length, which depends on which way it points.)
    let predicted = (cameras[v].fx / t) / (cameras[p].fx / s);
    let sized = c.foreshortened
        || o.foreshortened
        || ((o.scale / c.scale) / predicted).ln().abs() <= SCALE_SLACK.ln();
    inside
        && sized
        && off(&cameras[p], c.uv) <= EPIPOLAR_SLACK
        && off(&cameras[v], o.uv) <= EPIPOLAR_SLACK
}

/// How far (as a factor) the sizes of one thing in two views may disagree with what their
/// depths predict: the search's scales are 1.2 apart, and each view measures its own.
const SCALE_SLACK: f64 = 1.45;

/// Every epipolar search [`choose`] needs, in the order it reads them: for each primary view in
/// `primaries`, each of its candidates to follow (`followed`), each other view, the best matches
/// along that candidate's epipolar segment ([`along_line`]); a candidate found `unmoved` is
/// followed with each of the `whole` exemplars (the best peaks of all count). Made first and
/// on every core: the searches are independent, and most of the choice's time.
#[allow(clippy::too_many_arguments)]
pub fn line_searches(
    exemplar: &Exemplar,
    whole: &[&Exemplar],
    cameras: &[Camera],
    views: &[&Prepared],
    followed: &[Vec<Candidate>],
    primaries: &[usize],
    workspace: Option<&Workspace>,
    bonus: &(dyn Fn(usize, [f64; 2], f64) -> f64 + Sync),
) -> Vec<Vec<Candidate>> {
    let m = cameras.len();
    let searches: Vec<(usize, &Candidate, usize)> = primaries
        .iter()
        .flat_map(|&p| {
            followed[p]
                .iter()
                .flat_map(move |c| (0..m).filter(move |&v| v != p).map(move |v| (p, c, v)))
        })
        .collect();
    in_parallel(&searches, |&(p, c, v)| {
        // What did not move is looked for whole in the other views too, by each of its
        // readings; the best peaks of all of them count.
        if !c.unmoved || whole.is_empty() {
            return along_line(exemplar, cameras, views, p, c, v, workspace, bonus);
        }
        let mut peaks: Vec<Candidate> = whole
            .iter()
            .flat_map(|ex| along_line(ex, cameras, views, p, c, v, workspace, bonus))
            .collect();
        peaks.sort_by(|a, b| b.score.total_cmp(&a.score));
        peaks.truncate(LINE_PEAKS);
        peaks
    })
}

/// How far (as a factor) a thing's size in metres may differ from what the instruction shows
/// of it: one thing's size in another layout (the generator's by up to 15 %), a stand-in
/// camera's distance from the table (off by up to a sixth), the scale a match measures (within
/// a tenth).
const SIZE_SLACK: f64 = 1.5;

/// How far (metres) a thing found in the scene may stand above or below where the instruction
/// showed it: things rest where they stand, at their own height, and a match may sit off the
/// thing's centre by about half its size.
const HEIGHT_SLACK: f64 = 0.03;

/// What the instruction says of a thing's size: the ray of the instruction camera through it
/// (the thing lay somewhere along it, inside the workspace), and how many metres one
/// instruction pixel spans at each distance along that ray.
#[derive(Debug, Clone)]
pub struct Size {
    ray: Ray,
    /// The ray's parameters where it is inside the workspace.
    inside: (f64, f64),
    /// Metres per instruction pixel, per metre along the ray.
    metres_per_px_per_t: f64,
}

impl Size {
    /// From the ray of `camera` through its pixel `uv`, where the instruction showed the thing;
    /// one instruction pixel spans `px_per_px` pixels of `camera`.
    pub fn from_instruction(
        camera: &Camera,
        uv: [f64; 2],
        px_per_px: f64,
        workspace: &Workspace,
    ) -> Option<Size> {
        let ray = camera.unproject(Point2::new(uv[0], uv[1]))?;
        let inside = clip(ray.origin, ray.direction.into_inner(), workspace, 0.0)?;
        let depth_per_t = camera.point_in_camera(&ray.at(1.0)).z;
        (depth_per_t > 0.0).then_some(Size {
            ray,
            inside,
            metres_per_px_per_t: depth_per_t / camera.fx * px_per_px,
        })
    }

    /// The metres per instruction pixel where the instruction showed a thing that now stands at
    /// height `z`: along its ray, where that ray is within [`HEIGHT_SLACK`] of `z` (all of it
    /// inside the workspace, for a ray that runs level).
    fn expected(&self, z: f64) -> [f64; 2] {
        let (t0, t1) = self.inside;
        let (oz, dz) = (self.ray.origin.z, self.ray.direction.z);
        let (lo, hi) = if dz.abs() < 1e-9 {
            (t0, t1)
        } else {
            let (a, b) = ((z - HEIGHT_SLACK - oz) / dz, (z + HEIGHT_SLACK - oz) / dz);
            (a.min(b).clamp(t0, t1), a.max(b).clamp(t0, t1))
        };
        [lo, hi].map(|t| t * self.metres_per_px_per_t)
    }

    /// Whether the thing the two best finds of `choice` triangulate to is as large as the
    /// instruction shows it: the metres per instruction pixel at its depth, at the scale the
    /// best find was matched at, against those where the instruction's ray passes at its
    /// height. (A plate's patch matched on a cup's top, at half the plate's size, is not the
    /// plate.)
    pub fn admits(&self, cameras: &[Camera], choice: &[Option<Candidate>]) -> bool {
        let mut seen: Vec<(usize, Candidate)> = choice
            .iter()
            .enumerate()
            .filter_map(|(v, o)| Some((v, (*o)?)))
            .collect();
        seen.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
        let [(primary, c), (v, o), ..] = seen[..] else {
            return true;
        };
        let Some((x, _, _)) = meet(cameras, (primary, c.uv), (v, o.uv)) else {
            return true;
        };
        let cam = &cameras[primary];
        let depth = cam.point_in_camera(&x).z;
        if depth <= 0.0 {
            return true;
        }
        let found = c.scale * depth / cam.fx;
        let [lo, hi] = self.expected(x.z);
        (lo / SIZE_SLACK..=hi * SIZE_SLACK).contains(&found)
    }
}

/// One place per view (or none), chosen jointly: for each primary view in `primaries` and each
/// of its candidates to follow (`followed`, a few of its `candidates`), the best match along the
/// epipolar segment in every other view (`lines`, from [`line_searches`]), or that view's own
/// candidate on it; the combination with the largest total score. Matches below [`SEEN`] count
/// as not visible. Every find, the primary candidate's too, costs what `penalty` says (zero
/// when it is like the thing's own region; see the pointing stage). Combinations `allowed`
/// refuses (a spot another keypoint holds) are passed over.
#[allow(clippy::too_many_arguments)]
pub fn choose(
    cameras: &[Camera],
    candidates: &[Vec<Candidate>],
    followed: &[Vec<Candidate>],
    primaries: &[usize],
    workspace: Option<&Workspace>,
    lines: &[Vec<Candidate>],
    penalty: &dyn Fn(usize, &Candidate) -> f64,
    allowed: &dyn Fn(&[Option<Candidate>]) -> bool,
) -> Vec<Option<Candidate>> {
    // A find with its penalty taken off, and whether it had none (is like the thing).
    let judge = |v: usize, c: &Candidate| {
        let cost = penalty(v, c);
        (
            Candidate {
                score: c.score - cost,
                ..*c
            },
            cost <= 0.0,
        )
    };
    let m = cameras.len();
    let mut lines = lines.iter();
    let mut best: Option<(f64, Vec<Option<Candidate>>)> = None;
    for &p in primaries {
        for c in &followed[p] {
            let mut choice: Vec<Option<Candidate>> = vec![None; m];
            choice[p] = Some(*c);
            let mut total = judge(p, c).0.score;
            let mut seen = 1;
            for v in (0..m).filter(|&v| v != p) {
                let on_line = lines.next().map_or(&[][..], |l| &l[..]);
                // The view's own candidates that lie on the line: the line search sizes the thing
                // by the primary's measure of it, which a small thing can get wrong, while the
                // view's own search tries every size.
                let own = candidates[v]
                    .iter()
                    .filter(|o| consistent(cameras, p, c, v, o, workspace))
                    .max_by(|a, b| a.score.total_cmp(&b.score))
                    .copied();
                // The view's own find, when one lies on the line, is trusted over what the line
                // search turns up: it was the best of its view on its own, not merely the best
                // along a line that may cross a larger thing of the same colours.
                // Along the line, the highest peak seen that is like the thing.
                let line = on_line
                    .iter()
                    .filter(|l| l.score >= SEEN)
                    .map(|l| judge(v, l))
                    .find(|(_, fits)| *fits)
                    .or_else(|| on_line.first().map(|l| judge(v, l)))
                    .map(|(l, _)| l);
                let best = match own.map(|o| judge(v, &o)) {
                    Some((o, true)) if o.score >= SEEN => Some(o),
                    o => line
                        .into_iter()
                        .chain(o.map(|(o, _)| o))
                        .max_by(|a, b| a.score.total_cmp(&b.score)),
                };
                if let Some(found) = best
                    && found.score >= SEEN
                {
                    total += found.score;
                    seen += 1;
                    choice[v] = Some(found);
                }
            }
            // A thing seen in one view only cannot be placed: it loses to any seen in two.
            if !allowed(&choice) {
                continue;
            }
            let value = if seen >= 2 { total } else { total - 10.0 };
            if best.as_ref().is_none_or(|b| value > b.0) {
                best = Some((value, choice));
            }
        }
    }
    best.map(|b| b.1).unwrap_or_else(|| vec![None; m])
}

/// `f` of every item, in order, the items shared out over the processor's cores as each
/// thread becomes free (searches differ in length).
pub(super) fn in_parallel<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len());
    if threads <= 1 {
        return items.iter().map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        done.push((i, f(item)));
                    }
                    done
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    results.sort_by_key(|r| r.0);
    results.into_iter().map(|r| r.1).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cameras 0.7 m and 1.4 m from one point: a thing there looks twice as large in the
    /// nearer. Finds on each other's epipolar lines at that ratio of sizes are one thing; at the
    /// inverse ratio (a factor of four off), they are not.
    #[test]
    fn finds_in_two_views_agree_only_at_the_sizes_their_depths_predict() {
        let target = Point3::new(0.0, 0.6, 0.05);
        let near = Camera::look_at(
            640,
            480,
            560.0,
            target + nalgebra::Vector3::new(0.7, 0.0, 0.0),
            target,
            nalgebra::Vector3::z(),
        )
        .unwrap();
        let far = Camera::look_at(
            640,
            480,
            560.0,
            target + nalgebra::Vector3::new(0.0, -1.4, 0.0),
            target,
            nalgebra::Vector3::z(),
        )
        .unwrap();
        let cameras = [near, far];
        let at = |cam: &Camera, scale: f64| {
            let q = cam.project(&target).unwrap();
            Candidate {
                uv: [q.x, q.y],
                score: 1.0,
                scale,
                unmoved: false,
                centred: false,
                foreshortened: false,
            }
        };
        let (c, o) = (at(&cameras[0], 1.0), at(&cameras[1], 0.5));
        assert!(consistent(&cameras, 0, &c, 1, &o, None));
        // Within the slack of the search's scale steps, still one thing.
        assert!(consistent(&cameras, 0, &c, 1, &at(&cameras[1], 0.65), None));
        assert!(!consistent(&cameras, 0, &c, 1, &at(&cameras[1], 2.0), None));
        assert!(!consistent(&cameras, 0, &c, 1, &at(&cameras[1], 0.3), None));
        // An end of a bar is sized by the bar's length, which one view may see end on: its
        // scale says nothing of its depth, and only the sight lines decide.
        let end = Candidate {
            foreshortened: true,
            ..at(&cameras[1], 2.0)
        };
        assert!(consistent(&cameras, 0, &c, 1, &end, None));
        let beside = Candidate {
            uv: [
                end.uv[0] + 3.0 * EPIPOLAR_SLACK,
                end.uv[1] + 3.0 * EPIPOLAR_SLACK,
            ],
            ..end
        };
        assert!(!consistent(&cameras, 0, &c, 1, &beside, None));
    }

    /// A ball of radius 3 cm on the table, shown in the instruction by a camera 0.9 m from it,
    /// stands now somewhere else on the table, 0.7 m from one view and 1.2 m from another.
    /// Found there at the scale its distances say (the instruction's 0.9 m over each view's),
    /// it is as large as the instruction shows it, and within the slack (1.3 times either way)
    /// still; at half or twice that scale it is not, nor at the right scale 30 cm up in the
    /// air, where the instruction's ray passes nearer its camera (0.55 m), so that the ball
    /// would look larger there than the find does.
    #[test]
    fn a_find_is_as_large_as_the_instruction_shows_its_thing_at_its_height() {
        let up = nalgebra::Vector3::z();
        let was = Point3::new(0.1, 0.5, 0.03);
        let now = Point3::new(-0.15, 0.7, 0.03);
        let camera = |from: Point3<f64>, to: Point3<f64>, distance: f64| {
            let eye = to + (from - to).normalize() * distance;
            Camera::look_at(640, 480, 560.0, eye, to, up).unwrap()
        };
        let instruction = camera(Point3::new(0.6, 0.0, 0.8), was, 0.9);
        let views = [
            camera(Point3::new(-0.5, 0.2, 0.6), now, 0.7),
            camera(Point3::new(0.5, 1.4, 0.7), now, 1.2),
        ];
        let ws = Workspace {
            min: [-0.5, 0.25, 0.0],
            max: [0.5, 1.05, 0.55],
        };
        let q = instruction.project(&was).unwrap();
        let size = Size::from_instruction(&instruction, [q.x, q.y], 1.0, &ws).unwrap();
        let found = |at: Point3<f64>, factor: f64| {
            let choice: Vec<Option<Candidate>> = views
                .iter()
                .map(|v| {
                    let q = v.project(&at).unwrap();
                    let depth = v.point_in_camera(&at).z;
                    Some(Candidate {
                        uv: [q.x, q.y],
                        score: 1.0,
                        // view pixels per instruction pixel: 560·R/depth over 560·R/0.9
                        scale: factor * 0.9 / depth,
                        unmoved: false,
                        centred: false,
                        foreshortened: false,
                    })
                })
                .collect();
            size.admits(&views, &choice)
        };
        assert!(found(now, 1.0));
        assert!(found(now, 1.3) && found(now, 1.0 / 1.3));
        assert!(!found(now, 2.0) && !found(now, 0.5));
        assert!(!found(now + nalgebra::Vector3::new(0.0, 0.0, 0.3), 1.0));
    }

    #[test]
    fn a_ray_is_clipped_to_the_box() {
        let ws = Workspace {
            min: [0.0, 0.0, 0.0],
            max: [1.0, 1.0, 1.0],
        };
        let (t0, t1) = clip(
            Point3::new(-1.0, 0.5, 0.5),
            nalgebra::Vector3::x(),
            &ws,
            0.0,
        )
        .unwrap();
        assert!((t0 - 1.0).abs() < 1e-12 && (t1 - 2.0).abs() < 1e-12);
        assert!(
            clip(
                Point3::new(-1.0, 2.0, 0.5),
                nalgebra::Vector3::x(),
                &ws,
                0.0
            )
            .is_none()
        );
    }
}
