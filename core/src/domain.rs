//! Domain types shared by the server, the pipeline and the frontend: instructions (sketches and
//! text labels over an image), scenes (calibrated views) and plans. Their serde forms are the JSON
//! bodies of DESIGN §5; `validate` methods are the checks every entry point applies.

use serde::{Deserialize, Serialize};

use crate::camera::{CalibrationError, Camera, CameraCalibration};

/// How far outside its image a stroke point may lie, in pixels (a hand overshoots the edge).
pub const STROKE_MARGIN_PX: f64 = 16.0;
/// Longest text label, in characters.
pub const MAX_TEXT_CHARS: usize = 500;

/// A field-naming validation failure: `field` is a JSON path such as `strokes[2].points`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            message: message.into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum StrokeKind {
    /// A freehand pen stroke.
    Freehand,
    /// A straight line from the first point to the last.
    Line,
    /// Points from its first point to its last.
    Arrow,
    /// A closed loop: an ellipse or circle given by its sampled outline.
    Ellipse,
}

impl StrokeKind {
    pub const ALL: [&'static str; 4] = ["freehand", "line", "arrow", "ellipse"];
}

/// `#rrggbb`, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Color(pub [u8; 3]);

impl Color {
    pub fn parse(s: &str) -> Option<Color> {
        let hex = s.strip_prefix('#')?;
        if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
        Some(Color([byte(0)?, byte(2)?, byte(4)?]))
    }
}

impl std::fmt::Display for Color {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "#{:02x}{:02x}{:02x}", self.0[0], self.0[1], self.0[2])
    }
}

impl Serialize for Color {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Color {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Color::parse(&s).ok_or_else(|| {
            serde::de::Error::custom(format!("colour must be \"#rrggbb\", got {s:?}"))
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Stroke {
    pub kind: StrokeKind,
    /// Polyline `[[u, v], …]` in pixels of the instruction image; at least 2 points.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Vec<f64>>))]
    pub points: Vec<[f64; 2]>,
    /// `#rrggbb`
    #[cfg_attr(feature = "openapi", schema(value_type = String, example = "#ff0000"))]
    pub color: Color,
    /// Line width in pixels (default 4).
    #[serde(default = "default_stroke_width")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<f64>))]
    pub width: f64,
}

fn default_stroke_width() -> f64 {
    4.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TextLabel {
    /// 1 to 500 characters.
    pub text: String,
    /// Anchor `[u, v]` in pixels (the left end of the baseline, in the instruction image).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>))]
    pub at: [f64; 2],
    #[cfg_attr(feature = "openapi", schema(value_type = String))]
    pub color: Color,
    /// Font size in pixels (default 18).
    #[serde(default = "default_text_size")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<f64>))]
    pub size: f64,
}

fn default_text_size() -> f64 {
    18.0
}

/// What an operator drew: strokes and labels, in pixels of an image `width × height`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Sketch {
    #[serde(default)]
    pub strokes: Vec<Stroke>,
    #[serde(default)]
    pub texts: Vec<TextLabel>,
}

impl Sketch {
    /// Checks geometry against the image it is drawn on.
    pub fn validate(&self, width: u32, height: u32) -> Result<(), FieldError> {
        let (w, h) = (f64::from(width), f64::from(height));
        let inside = |p: &[f64; 2]| {
            p[0].is_finite()
                && p[1].is_finite()
                && p[0] >= -STROKE_MARGIN_PX
                && p[1] >= -STROKE_MARGIN_PX
                && p[0] <= w + STROKE_MARGIN_PX
                && p[1] <= h + STROKE_MARGIN_PX
        };
        for (i, stroke) in self.strokes.iter().enumerate() {
            if stroke.points.len() < 2 {
                return Err(FieldError::new(
                    format!("strokes[{i}].points"),
                    format!(
                        "a stroke needs at least 2 points, got {}",
                        stroke.points.len()
                    ),
                ));
            }
            if let Some((j, p)) = stroke.points.iter().enumerate().find(|(_, p)| !inside(p)) {
                return Err(FieldError::new(
                    format!("strokes[{i}].points[{j}]"),
                    format!(
                        "point [{}, {}] lies outside the {width}×{height} image",
                        p[0], p[1]
                    ),
                ));
            }
            if !(stroke.width.is_finite() && stroke.width > 0.0 && stroke.width <= 200.0) {
                return Err(FieldError::new(
                    format!("strokes[{i}].width"),
                    format!("width must be between 0 and 200 px, got {}", stroke.width),
                ));
            }
        }
        for (i, text) in self.texts.iter().enumerate() {
            let chars = text.text.chars().count();
            if text.text.trim().is_empty() {
                return Err(FieldError::new(
                    format!("texts[{i}].text"),
                    "text must not be empty",
                ));
            }
            if chars > MAX_TEXT_CHARS {
                return Err(FieldError::new(
                    format!("texts[{i}].text"),
                    format!("text is {chars} characters long; at most {MAX_TEXT_CHARS} allowed"),
                ));
            }
            if !inside(&text.at) {
                return Err(FieldError::new(
                    format!("texts[{i}].at"),
                    format!(
                        "anchor [{}, {}] lies outside the {width}×{height} image",
                        text.at[0], text.at[1]
                    ),
                ));
            }
            if !(text.size.is_finite() && text.size > 0.0 && text.size <= 400.0) {
                return Err(FieldError::new(
                    format!("texts[{i}].size"),
                    format!("size must be between 0 and 400 px, got {}", text.size),
                ));
            }
        }
        Ok(())
    }
}

/// Axis-aligned box in the world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>))]
    pub min: [f64; 3],
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>))]
    pub max: [f64; 3],
}

impl Workspace {
    pub fn validate(&self) -> Result<(), FieldError> {
        for axis in 0..3 {
            let (lo, hi) = (self.min[axis], self.max[axis]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(FieldError::new(
                    "workspace",
                    format!("min[{axis}] = {lo} must be finite and below max[{axis}] = {hi}"),
                ));
            }
        }
        Ok(())
    }

    pub fn contains(&self, p: [f64; 3], margin: f64) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] - margin && p[a] <= self.max[a] + margin)
    }

    pub fn centre(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| 0.5 * (self.min[a] + self.max[a]))
    }
}

/// Checks one view's calibration and that it matches the image it describes.
pub fn validate_view_camera(
    index: usize,
    calibration: &CameraCalibration,
    image_size: Option<(u32, u32)>,
) -> Result<Camera, FieldError> {
    let camera = Camera::from_calibration(calibration).map_err(|e: CalibrationError| {
        FieldError::new(format!("views[{index}].camera"), e.to_string())
    })?;
    if let Some((w, h)) = image_size
        && (w, h) != (calibration.width, calibration.height)
    {
        return Err(FieldError::new(
            format!("views[{index}].camera"),
            format!(
                "calibration is for a {}×{} image but the view's image is {w}×{h}",
                calibration.width, calibration.height
            ),
        ));
    }
    Ok(camera)
}

/// Smallest angle between two views' rays to what they both see: below it, depth along the rays
/// is not determined (two copies of one camera).
pub const MIN_PARALLAX_DEGREES: f64 = 2.0;

/// Checks that a scene's views can be lifted from: each looks at the workspace (it lies in
/// front and projects near the image), and two of them see it from directions at least
/// [`MIN_PARALLAX_DEGREES`] apart. Without a workspace, the point two views look at is where
/// their optical axes pass closest, which must lie in front of both.
pub fn validate_scene_views(
    cameras: &[Camera],
    workspace: Option<&Workspace>,
) -> Result<(), FieldError> {
    use nalgebra::Point3;
    // A target may project up to a quarter of the image outside it and still be "in view".
    let sees = |camera: &Camera, target: &Point3<f64>| {
        camera.project(target).is_some_and(|uv| {
            let (w, h) = (f64::from(camera.width), f64::from(camera.height));
            (-0.25 * w..=1.25 * w).contains(&uv.x) && (-0.25 * h..=1.25 * h).contains(&uv.y)
        })
    };
    let parallax = |a: &Camera, b: &Camera, target: &Point3<f64>| {
        let (ra, rb) = ((target - a.centre()), (target - b.centre()));
        let cos = ra.dot(&rb) / (ra.norm() * rb.norm()).max(f64::MIN_POSITIVE);
        cos.clamp(-1.0, 1.0).acos().to_degrees()
    };
    let mut widest: Option<(usize, usize, f64)> = None;
    if let Some(ws) = workspace {
        let centre = Point3::from(ws.centre());
        for (i, camera) in cameras.iter().enumerate() {
            if !sees(camera, &centre) {
                let c = ws.centre();
                return Err(FieldError::new(
                    format!("views[{i}].camera"),
                    format!(
                        "this camera does not look at the workspace: its centre ({:.3}, {:.3}, {:.3}) is \
                         behind the camera or far outside its image. Check world_from_camera (it maps \
                         camera to world, not world to camera) and its convention",
                        c[0], c[1], c[2]
                    ),
                ));
            }
        }
        for i in 0..cameras.len() {
            for j in i + 1..cameras.len() {
                let angle = parallax(&cameras[i], &cameras[j], &centre);
                if widest.is_none_or(|(_, _, best)| angle > best) {
                    widest = Some((i, j, angle));
                }
            }
        }
    } else {
        for i in 0..cameras.len() {
            for j in i + 1..cameras.len() {
                let (a, b) = (&cameras[i], &cameras[j]);
                let Some(target) = closest_approach(a, b) else {
                    continue;
                };
                if sees(a, &target) && sees(b, &target) {
                    let angle = parallax(a, b, &target);
                    if widest.is_none_or(|(_, _, best)| angle > best) {
                        widest = Some((i, j, angle));
                    }
                }
            }
        }
    }
    match widest {
        Some((_, _, angle)) if angle >= MIN_PARALLAX_DEGREES => Ok(()),
        Some((i, j, angle)) => Err(FieldError::new(
            "views",
            format!(
                "no two views see the scene from directions at least {MIN_PARALLAX_DEGREES}° apart \
                 (the widest pair, views {i} and {j}, are {angle:.2}° apart): lifting to 3D needs two \
                 different viewpoints. Check that the views' calibrations are not copies of one another"
            ),
        )),
        None => Err(FieldError::new(
            "views",
            "no two views look at a common point in front of both: check each world_from_camera \
             (it maps camera to world, not world to camera) or give the scene a workspace",
        )),
    }
}

/// The midpoint of the shortest segment between two cameras' optical axes, when it lies in
/// front of both; `None` for parallel axes or a point behind either camera.
fn closest_approach(a: &Camera, b: &Camera) -> Option<nalgebra::Point3<f64>> {
    let axis = |c: &Camera| crate::camera::Ray {
        origin: c.centre(),
        direction: nalgebra::Unit::new_unchecked(c.optical_axis()),
    };
    let (ra, rb) = (axis(a), axis(b));
    let (s, t) = ra.closest_approach(&rb)?;
    (s > 0.0 && t > 0.0).then(|| nalgebra::center(&ra.at(s), &rb.at(t)))
}

/// Gripper state: 0 open, 1 closed.
pub type Gripper = f64;

/// A unit quaternion `[x, y, z, w]`.
pub type Quaternion = [f64; 4];
