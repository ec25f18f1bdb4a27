//! `/api/scenes`: real Meta-World scenes, and calibrations that must be refused.

use serde_json::{Value, json};

use crate::helpers::*;

#[tokio::test]
async fn fixture_scenes_are_stored_listed_and_deleted() {
    let app = spawn_app().await;
    let a = fixture_scene(&app, "coffee-push-v3", "seed101").await;
    let b = fixture_scene(&app, "plate-slide-v3", "seed102").await;
    let scene = app.get_json(&format!("/api/scenes/{a}")).await;
    assert_eq!(scene["views"].as_array().unwrap().len(), 2);
    assert_eq!(scene["views"][0]["camera"]["width"], 480);
    assert!(scene["workspace"]["min"].is_array());

    let p1 = app.get_json("/api/scenes?limit=1").await;
    assert_eq!(p1["items"][0]["id"], b.as_str());
    let c = p1["next_cursor"].as_str().unwrap();
    let p2 = app
        .get_json(&format!("/api/scenes?limit=1&cursor={c}"))
        .await;
    assert_eq!(p2["items"][0]["id"], a.as_str());
    assert!(p2["next_cursor"].is_null());

    assert_eq!(
        app.delete(&format!("/api/scenes/{b}"))
            .send()
            .await
            .unwrap()
            .status(),
        204
    );
    assert_problem(
        app.get(&format!("/api/scenes/{b}")).send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_eq!(app.count("/api/scenes").await, 1);
}

#[tokio::test]
async fn bad_scenes_get_field_problems_and_nothing_is_written() {
    let app = spawn_app().await;
    let i1 = app.upload_png(png(64, 48, 1)).await;
    let i2 = app.upload_png(png(64, 48, 2)).await;
    let good = json!({"name": "s", "views": [
        {"image_id": i1, "camera": camera(64, 48)},
        {"image_id": i2, "camera": camera_beside(64, 48)}
    ], "workspace": {"min": [-1.0, -1.0, 0.0], "max": [1.0, 1.0, 1.0]}});

    let mut singular = good.clone();
    singular["views"][0]["camera"]["world_from_camera"] = json!([
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0]
    ]);
    let mut reflected = good.clone();
    reflected["views"][1]["camera"]["world_from_camera"][0][0] = json!(-1.0);
    let mut wrong_size = good.clone();
    wrong_size["views"][1]["camera"]["width"] = json!(640);
    let mut zero_focal = good.clone();
    zero_focal["views"][0]["camera"]["fx"] = json!(0.0);
    let mut one_view = good.clone();
    one_view["views"] = json!([good["views"][0]]);
    let mut unknown_image = good.clone();
    unknown_image["views"][1]["image_id"] = json!("img_nope");
    let mut bad_workspace = good.clone();
    bad_workspace["workspace"]["max"][2] = json!(-5.0);
    let mut wrong_type = good.clone();
    wrong_type["views"][0]["camera"]["fx"] = json!("fifty");
    let mut bad_convention = good.clone();
    bad_convention["views"][0]["camera"]["convention"] = json!("directx");
    let mut no_name = good.clone();
    no_name["name"] = json!(" ");

    let cases = [
        (singular, "views[0].camera"),
        (reflected, "views[1].camera"),
        (wrong_size, "views[1].camera"),
        (zero_focal, "views[0].camera"),
        (one_view, "views"),
        (unknown_image, "views[1].image_id"),
        (bad_workspace, "workspace"),
        (wrong_type, "views[0].camera.fx"),
        (bad_convention, "views[0].camera.convention"),
        (no_name, "name"),
    ];
    for (body, field) in cases {
        let p = assert_problem(app.post_json("/api/scenes", &body).await, 422, Some(field)).await;
        assert!(!p["detail"].as_str().unwrap().is_empty());
    }
    let r = app
        .post("/api/scenes")
        .header("content-type", "application/json")
        .body("{\"name\": \"x\", ")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, None).await;
    assert_eq!(app.count("/api/scenes").await, 0);

    let r = app.post_json("/api/scenes", &good).await;
    assert_eq!(r.status(), 201);
    let _: Value = r.json().await.unwrap();
    assert_problem(
        app.get("/api/scenes/scn_nope").send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_problem(
        app.delete("/api/scenes/scn_nope").send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_eq!(app.count("/api/scenes").await, 1);
    app.assert_alive().await;
}
