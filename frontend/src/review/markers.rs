//! Where a view's image sits on its canvas ([`Fit`]) and which marker a pointer grabs
//! ([`hit_test`]).

/// How far from a marker (in CSS pixels on screen, whatever the canvas's scale) a pointer still
/// grabs it: a fingertip's width, a little more than the 6 px keypoint marker.
pub const HIT_RADIUS_PX: f64 = 12.0;

/// How a view's image is drawn on its canvas: scaled to fit, anchored at the top-left corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// CSS pixels per image pixel.
    pub scale: f64,
    pub image_width: f64,
    pub image_height: f64,
}

impl Fit {
    /// The fit of an `image_width × image_height` image on a `canvas_width × canvas_height`
    /// (CSS pixels) canvas.
    pub fn new(canvas_width: f64, canvas_height: f64, image_width: f64, image_height: f64) -> Fit {
        let (iw, ih) = (image_width.max(1.0), image_height.max(1.0));
        let scale = (canvas_width / iw).min(canvas_height / ih);
        Fit {
            scale: if scale.is_finite() && scale > 0.0 {
                scale
            } else {
                1.0
            },
            image_width: iw,
            image_height: ih,
        }
    }

    /// A point on the canvas (CSS pixels from its top-left corner) in image pixels.
    pub fn to_image(&self, at: [f64; 2]) -> [f64; 2] {
        [at[0] / self.scale, at[1] / self.scale]
    }

    /// An image pixel on the canvas, in CSS pixels.
    pub fn to_canvas(&self, uv: [f64; 2]) -> [f64; 2] {
        [uv[0] * self.scale, uv[1] * self.scale]
    }

    /// `radius` screen pixels in image pixels.
    pub fn image_radius(&self, radius: f64) -> f64 {
        radius / self.scale
    }

    /// Where a marker at `origin` (image pixels) goes when the pointer that grabbed it at
    /// `from` moves to `to` (CSS pixels): by the pointer's motion, so a marker grabbed off its
    /// centre does not jump under the pointer. Clamped like [`Fit::clamp`].
    pub fn dragged(&self, origin: [f64; 2], from: [f64; 2], to: [f64; 2]) -> [f64; 2] {
        self.clamp([
            origin[0] + (to[0] - from[0]) / self.scale,
            origin[1] + (to[1] - from[1]) / self.scale,
        ])
    }

    /// `uv` kept on the image (the server refuses pixels outside it) and rounded to a tenth of
    /// a pixel, finer than any hand places a marker.
    pub fn clamp(&self, uv: [f64; 2]) -> [f64; 2] {
        let keep = |x: f64, max: f64| ((x.clamp(0.0, max - 1.0)) * 10.0).round() / 10.0;
        [
            keep(uv[0], self.image_width.max(1.0)),
            keep(uv[1], self.image_height.max(1.0)),
        ]
    }
}

/// What a pointer grabbed in one view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Keypoint `i`'s marker.
    Keypoint(usize),
    /// Step `t` of the view's 2D trajectory.
    Step(usize),
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The marker under `at` (image pixels) within `radius` (image pixels): the nearest keypoint if
/// any is in reach, else the nearest trajectory step. Keypoints win because their markers are
/// drawn on top and the trajectory usually runs right through them, so a pointer on a red
/// marker means the keypoint.
pub fn hit_test(
    keypoints: &[(usize, [f64; 2])],
    trajectory: &[[f64; 2]],
    at: [f64; 2],
    radius: f64,
) -> Option<Target> {
    let nearest = |points: &mut dyn Iterator<Item = (usize, [f64; 2])>| {
        points
            .map(|(i, p)| (i, distance(p, at)))
            .filter(|(_, d)| *d <= radius)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    };
    if let Some(k) = nearest(&mut keypoints.iter().copied()) {
        return Some(Target::Keypoint(k));
    }
    nearest(&mut trajectory.iter().copied().enumerate()).map(Target::Step)
}

#[cfg(test)]
mod tests {
    use crate::review::test_plan as plan;
    use crate::review::*;

    #[test]
    fn the_fit_maps_between_canvas_and_image_pixels() {
        // A 640×480 image on a 320×240 canvas: half size.
        let fit = Fit::new(320.0, 240.0, 640.0, 480.0);
        assert_eq!(fit.scale, 0.5);
        assert_eq!(fit.to_image([50.0, 20.0]), [100.0, 40.0]);
        assert_eq!(fit.to_canvas([100.0, 40.0]), [50.0, 20.0]);
        assert_eq!(fit.image_radius(12.0), 24.0);
        // A canvas of another shape: the narrower side decides.
        assert_eq!(Fit::new(640.0, 100.0, 640.0, 480.0).scale, 100.0 / 480.0);
        // Nothing to fit yet (image not loaded, canvas not laid out) is not a division by zero.
        assert_eq!(Fit::new(0.0, 0.0, 0.0, 0.0).scale, 1.0);
        assert_eq!(fit.clamp([-3.0, 500.04]), [0.0, 479.0]);
        assert_eq!(fit.clamp([12.345, 7.0]), [12.3, 7.0]);
        // A drag moves the marker by the pointer's motion, in image pixels, wherever it was
        // grabbed, and never off the image.
        assert_eq!(
            fit.dragged([100.0, 40.0], [53.0, 18.0], [83.0, 38.0]),
            [160.0, 80.0]
        );
        assert_eq!(
            fit.dragged([630.0, 40.0], [0.0, 0.0], [100.0, 0.0]),
            [639.0, 40.0]
        );
    }

    #[test]
    fn a_pointer_grabs_the_nearest_marker_in_reach_keypoints_first() {
        let p = plan();
        let edits = Edits::default();
        let kps = edits.keypoints_in(&p, 0);
        let traj = edits.trajectory(&p, 0);
        // On the keypoint, with trajectory step 0 two pixels away: the keypoint wins.
        assert_eq!(
            hit_test(&kps, &traj, [101.0, 51.0], 10.0),
            Some(Target::Keypoint(0))
        );
        // Between steps 1 and 2, nearer 2.
        assert_eq!(
            hit_test(&kps, &traj, [133.0, 66.0], 10.0),
            Some(Target::Step(2))
        );
        // Out of reach of everything.
        assert_eq!(hit_test(&kps, &traj, [300.0, 300.0], 10.0), None);
        // The reach is in image pixels: 12 screen px on a half-size canvas reach 24 image px.
        let fit = Fit::new(320.0, 240.0, 640.0, 480.0);
        let at = fit.to_image([70.0, 45.0]); // 20 image px below step 2
        assert_eq!(
            hit_test(&kps, &traj, at, fit.image_radius(HIT_RADIUS_PX)),
            Some(Target::Step(2))
        );
        assert_eq!(hit_test(&kps, &traj, at, HIT_RADIUS_PX), None);
        // Keypoint 1 is not visible in view 0, so it cannot be grabbed there.
        assert!(kps.iter().all(|(k, _)| *k == 0));
    }
}
