//! The camera model against ground truth: the Meta-World fixtures' published projections,
//! hand-computed OpenGL/OpenCV conversions, distortion round trips, and calibration checks.

mod common;

use common::*;
use crossinstruct_core::camera::{
    CalibrationError, Camera, CameraCalibration, Convention, Distortion,
};
use nalgebra::{Point2, Point3, Vector2, Vector3};
use proptest::prelude::*;

#[test]
fn fixture_truth_points_project_to_their_published_pixels() {
    let mut checked = 0;
    for scene in fixture_scenes() {
        for point in scene.truth["points"].as_array().unwrap() {
            let position = vec3(&point["position"]);
            for (view, pixel) in point["pixels"].as_array().unwrap().iter().enumerate() {
                let uv = Point2::new(
                    pixel["uv"][0].as_f64().unwrap(),
                    pixel["uv"][1].as_f64().unwrap(),
                );
                let projected = scene.cameras[view].project(&position).expect("in front");
                // The fixture stores uv rounded to 1e-3 px and states agreement within 5e-4 px.
                let error = (projected - uv).norm();
                assert!(
                    error <= 1e-3,
                    "{} {} {} view {view}: projected {projected:?}, published {uv:?}",
                    scene.task,
                    scene.seed,
                    point["name"]
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 60, "only {checked} pixels checked");
}

#[test]
fn fixture_cameras_survive_an_opengl_round_trip_exactly() {
    for scene in fixture_scenes() {
        for (camera, calibration) in scene.cameras.iter().zip(&scene.calibrations) {
            let gl = camera.to_calibration(Convention::Opengl);
            assert_eq!(gl.convention, Convention::Opengl);
            let back = Camera::from_calibration(&gl)
                .unwrap()
                .to_calibration(Convention::Opencv);
            // Flipping two axes only changes signs, so the round trip is exact.
            assert_eq!(back.world_from_camera, calibration.world_from_camera);
            assert_eq!(
                (back.fx, back.fy, back.cx, back.cy),
                (
                    calibration.fx,
                    calibration.fy,
                    calibration.cx,
                    calibration.cy
                )
            );
        }
    }
}

fn calibration(world_from_camera: [[f64; 4]; 4], convention: Convention) -> CameraCalibration {
    CameraCalibration {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 510.0,
        cx: 320.0,
        cy: 240.0,
        distortion: None,
        world_from_camera,
        convention,
    }
}

#[test]
fn opengl_camera_looking_down_projects_as_computed_by_hand() {
    // An OpenGL camera 1 m above the origin with identity rotation looks down world −z, its +y
    // (image up) along world +y. The point (0.1, 0.2, 0) is 1 m in front, right and up in the
    // image: u = 320 + 500·0.1 = 370, v = 240 − 510·0.2 = 138.
    let m = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 1.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let camera = Camera::from_calibration(&calibration(m, Convention::Opengl)).unwrap();
    let p = camera.project(&Point3::new(0.1, 0.2, 0.0)).unwrap();
    assert!((p - Point2::new(370.0, 138.0)).norm() < 1e-12, "{p:?}");
    // The same pose read as OpenCV looks up, so the point is behind it.
    let cv = Camera::from_calibration(&calibration(m, Convention::Opencv)).unwrap();
    assert!(cv.project(&Point3::new(0.1, 0.2, 0.0)).is_none());
    assert!((camera.optical_axis() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-15);
}

#[test]
fn opencv_camera_projects_as_computed_by_hand() {
    // Camera at (0, −1, 0) looking along +y: camera x = world x, camera y (down) = world −z.
    let m = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, -1.0],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let camera = Camera::from_calibration(&calibration(m, Convention::Opencv)).unwrap();
    // (0.2, 1, 0.1) is 2 m deep: u = 320 + 500·0.1 = 370, v = 240 + 510·(−0.05) = 214.5.
    let p = camera.project(&Point3::new(0.2, 1.0, 0.1)).unwrap();
    assert!((p - Point2::new(370.0, 214.5)).norm() < 1e-12, "{p:?}");
}

fn distortion() -> Distortion {
    Distortion {
        k1: -0.28,
        k2: 0.09,
        p1: 1.2e-3,
        p2: -8e-4,
        k3: -0.012,
    }
}

proptest! {
    #[test]
    fn undistort_inverts_distort(x in -0.6f64..0.6, y in -0.45f64..0.45) {
        let d = distortion();
        let n = Vector2::new(x, y);
        let back = d.undistort(d.distort(n)).expect("converges inside the image");
        prop_assert!((back - n).norm() < 1e-12, "{n:?} → {back:?}");
    }

    #[test]
    fn projection_inverts_unprojection(u in 0.0f64..639.0, v in 0.0f64..479.0, depth in 0.1f64..5.0, seed in 0u64..1000) {
        let mut r = rng(seed);
        let camera = random_rig(&mut r, 1).remove(0).with_distortion([-0.28, 0.09, 1.2e-3, -8e-4, -0.012]);
        let pixel = Point2::new(u, v);
        let ray = camera.unproject(pixel).expect("undistortable");
        let point = ray.at(depth);
        let back = camera.project(&point).expect("in front");
        prop_assert!((back - pixel).norm() < 1e-9, "{pixel:?} → {back:?}");
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences(seed in 0u64..500) {
        let mut r = rng(seed);
        let camera = random_rig(&mut r, 1).remove(0).with_distortion([-0.2, 0.05, 1e-3, -5e-4, 0.0]);
        let x = random_workspace_point(&mut r);
        let (_, j) = camera.project_with_jacobian(&x).unwrap();
        let h = 1e-6;
        for axis in 0..3 {
            let mut dx = Vector3::zeros();
            dx[axis] = h;
            let numeric = (camera.project(&(x + dx)).unwrap() - camera.project(&(x - dx)).unwrap()) / (2.0 * h);
            // Central differences are exact to O(h²·f''') ≈ 1e-12·(f/z³) ≪ 1e-4 px/m here.
            prop_assert!((numeric - j.column(axis)).norm() < 1e-4, "axis {axis}: {numeric:?} vs {:?}", j.column(axis));
        }
    }
}

#[test]
fn bad_calibrations_are_rejected_naming_the_field_and_value() {
    let good = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let base = calibration(good, Convention::Opencv);
    assert!(Camera::from_calibration(&base).is_ok());

    let check =
        |c: CameraCalibration, expect: &dyn Fn(&CalibrationError) -> bool, words: &[&str]| {
            let e = Camera::from_calibration(&c).expect_err("must be rejected");
            assert!(expect(&e), "unexpected error {e:?}");
            let message = e.to_string();
            for w in words {
                assert!(message.contains(w), "{message:?} lacks {w:?}");
            }
        };
    check(
        CameraCalibration {
            fx: -500.0,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::NonPositiveFocal { .. }),
        &["fx", "-500"],
    );
    check(
        CameraCalibration {
            fy: 0.0,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::NonPositiveFocal { .. }),
        &["fy", "0"],
    );
    check(
        CameraCalibration {
            fx: f64::NAN,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::NotFinite { .. }),
        &["fx", "NaN"],
    );
    check(
        CameraCalibration {
            width: 0,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::EmptyImage { .. }),
        &["width 0"],
    );
    check(
        CameraCalibration {
            cx: 5000.0,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::PrincipalPointOutside { .. }),
        &["cx", "5000"],
    );
    check(
        CameraCalibration {
            distortion: Some(vec![0.1, 0.2]),
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::DistortionLength(2)),
        &["distortion", "2"],
    );
    check(
        CameraCalibration {
            distortion: Some(vec![-3.0, 0.0, 0.0, 0.0, 0.0]),
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::DistortionNotInvertible { .. }),
        &["distortion"],
    );

    let mut scaled = good;
    scaled[0][0] = 1.01;
    check(
        CameraCalibration {
            world_from_camera: scaled,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::NotOrthonormal { .. }),
        &["world_from_camera", "orthonormal"],
    );
    let mut reflected = good;
    reflected[2][2] = -1.0;
    check(
        CameraCalibration {
            world_from_camera: reflected,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::BadDeterminant { .. }),
        &["world_from_camera", "-1"],
    );
    let mut singular = good;
    singular[2] = [0.0, 0.0, 0.0, 0.0];
    check(
        CameraCalibration {
            world_from_camera: singular,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::BadDeterminant { .. }),
        &["world_from_camera", "singular"],
    );
    let mut perspective = good;
    perspective[3] = [0.0, 0.0, 0.1, 1.0];
    check(
        CameraCalibration {
            world_from_camera: perspective,
            ..base.clone()
        },
        &|e| matches!(e, CalibrationError::NotRigidLastRow(_)),
        &["last row"],
    );

    // Just inside the 1e-6 tolerance is accepted; just outside is not.
    let mut nearly = good;
    nearly[0][0] = 1.0 + 4e-7;
    assert!(
        Camera::from_calibration(&CameraCalibration {
            world_from_camera: nearly,
            ..base.clone()
        })
        .is_ok()
    );
    nearly[0][0] = 1.0 + 3e-6;
    assert!(
        Camera::from_calibration(&CameraCalibration {
            world_from_camera: nearly,
            ..base
        })
        .is_err()
    );
}

#[test]
fn calibration_json_accepts_both_conventions_and_rejects_unknown_fields() {
    let json = r#"{"width":480,"height":480,"fx":415.7,"fy":415.7,"cx":239.5,"cy":239.5,
        "world_from_camera":[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],"convention":"opengl"}"#;
    let c: CameraCalibration = serde_json::from_str(json).unwrap();
    assert_eq!(c.convention, Convention::Opengl);
    let no_convention = json.replace(r#","convention":"opengl""#, "");
    let c: CameraCalibration = serde_json::from_str(&no_convention).unwrap();
    assert_eq!(c.convention, Convention::Opencv, "opencv is the default");
    let typo = json.replace("\"fx\"", "\"fxx\"");
    assert!(serde_json::from_str::<CameraCalibration>(&typo).is_err());
}
