//! Fuzzing of the parsers that take a client's bytes: calibration JSON and instruction sketches.
//! Each runs a bounded number of proptest cases in the test suite (`PROPTEST_CASES` raises it for
//! a longer run). The property is the one a server needs: any input is either accepted or
//! refused with a message naming a field — never a panic, and nothing accepted that the
//! geometry cannot use.

use crossinstruct_core::camera::{Camera, CameraCalibration};
use crossinstruct_core::domain::{Sketch, validate_scene_views};
use proptest::prelude::*;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1000),
        ..ProptestConfig::default()
    }
}

/// Numbers a hostile client would try: ordinary values, extremes, and the edges between.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e3f64..1e3,
        Just(0.0),
        Just(-0.0),
        Just(1e300),
        Just(-1e300),
        Just(1e-300),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
        any::<f64>().prop_filter("JSON numbers are finite", |v| v.is_finite()),
    ]
}

/// Calibrations around a valid one: a rigid pose (from Euler angles) or an arbitrary matrix,
/// sizes and intrinsics from ordinary to absurd.
fn calibration_json() -> impl Strategy<Value = serde_json::Value> {
    let rigid = (
        proptest::array::uniform3(-3.2f64..3.2),
        proptest::array::uniform3(-2.0f64..2.0),
    )
        .prop_map(|([r, p, y], t)| {
            let m = nalgebra::Rotation3::from_euler_angles(r, p, y).into_inner();
            [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)], t[0]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)], t[1]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)], t[2]],
                [0.0, 0.0, 0.0, 1.0],
            ]
        });
    let pose = prop_oneof![
        3 => rigid,
        1 => proptest::array::uniform4(proptest::array::uniform4(number())),
    ];
    let intrinsic = prop_oneof![3 => 20.0f64..3000.0, 1 => number()];
    (
        (1u32..5000, 1u32..5000),
        proptest::array::uniform4(intrinsic),
        pose,
        proptest::option::of(proptest::collection::vec(-0.5f64..0.5, 0..7)),
        prop_oneof![Just("opencv"), Just("opengl"), Just("directx")],
    )
        .prop_map(
            |((width, height), [fx, fy, cx, cy], m, distortion, convention)| {
                serde_json::json!({
                    "width": width, "height": height, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                    "world_from_camera": m, "distortion": distortion, "convention": convention,
                })
            },
        )
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn calibration_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(c) = serde_json::from_slice::<CameraCalibration>(&bytes) {
            let _ = Camera::from_calibration(&c);
        }
    }

    #[test]
    fn an_accepted_calibration_projects_its_own_rays(value in calibration_json()) {
        let Ok(c) = serde_json::from_value::<CameraCalibration>(value) else { return Ok(()) };
        let Ok(camera) = Camera::from_calibration(&c) else { return Ok(()) };
        // A pixel's ray, one metre out, projects back onto the pixel.
        let uv = nalgebra::Point2::new(f64::from(c.width) / 2.0, f64::from(c.height) / 2.0);
        let Some(ray) = camera.unproject(uv) else { return Ok(()) };
        let point = ray.origin + ray.direction.into_inner();
        let back = camera.project(&point);
        prop_assert!(back.is_some_and(|b| (b - uv).norm() < 1e-3 * f64::from(c.width.max(c.height))),
            "{c:?}: {uv:?} came back as {back:?}");
        // And a scene of it twice is refused, never a panic.
        prop_assert!(validate_scene_views(&[camera.clone(), camera], None).is_err());
    }

    #[test]
    fn sketch_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), w in 0u32..4000, h in 0u32..4000) {
        if let Ok(sketch) = serde_json::from_slice::<Sketch>(&bytes) {
            let _ = sketch.validate(w, h);
        }
    }

    #[test]
    fn structured_sketches_are_accepted_or_refused_by_field(
        points in proptest::collection::vec((number(), number()), 0..40),
        kind in prop_oneof![Just("arrow"), Just("line"), Just("loop"), Just("spiral")],
        width in 0u32..100,
        text in ".{0,300}",
        at in (number(), number()),
    ) {
        let value = serde_json::json!({
            "strokes": [{"kind": kind, "points": points.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>(),
                         "color": "#ff0000", "width": width}],
            "texts": [{"text": text, "at": [at.0, at.1], "color": "#ffffff", "size": 12}],
        });
        if let Ok(sketch) = serde_json::from_value::<Sketch>(value)
            && let Err(e) = sketch.validate(640, 480)
        {
            prop_assert!(!e.field.is_empty() && !e.message.is_empty());
        }
    }
}
