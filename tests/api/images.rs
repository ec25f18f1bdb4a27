//! `/api/images`.

use serde_json::Value;

use crate::helpers::*;

#[tokio::test]
async fn png_and_jpeg_round_trip_and_are_stored_once() {
    let app = spawn_app().await;
    let bytes = png(32, 20, 3);
    let r = app.upload(bytes.clone(), "image/png").await;
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let img: Value = r.json().await.unwrap();
    assert_eq!(img["width"], 32);
    assert_eq!(img["height"], 20);
    assert_eq!(img["sha256"].as_str().unwrap().len(), 64);
    assert_eq!(
        location,
        format!("/api/images/{}", img["id"].as_str().unwrap())
    );

    let got = app.get(&location).send().await.unwrap();
    assert_eq!(got.status(), 200);
    assert_eq!(got.headers()["content-type"], "image/png");
    assert_eq!(got.bytes().await.unwrap().to_vec(), bytes);

    // The same bytes again: the same image, not a second copy.
    let again = app.upload(bytes, "image/png").await;
    assert_eq!(again.status(), 200);
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], img["id"]);

    let j = app.upload(jpeg(16, 16), "image/jpeg").await;
    assert_eq!(j.status(), 201);
    let j: Value = j.json().await.unwrap();
    let got = app
        .get(&format!("/api/images/{}", j["id"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(got.headers()["content-type"], "image/jpeg");

    assert_eq!(app.count("/api/images").await, 2);
}

#[tokio::test]
async fn bad_images_are_refused_and_nothing_is_stored() {
    let app = spawn_with(Options {
        args: vec![
            "--max-image-bytes".into(),
            "20000".into(),
            "--max-image-side".into(),
            "100".into(),
        ],
        ..Options::default()
    })
    .await;
    // Truncated PNG.
    let mut truncated = png(64, 64, 9);
    truncated.truncate(truncated.len() / 2);
    assert_problem(app.upload(truncated, "image/png").await, 422, Some("body")).await;
    // A text file sent as an image.
    assert_problem(
        app.upload(b"hello, I am text\n".to_vec(), "image/png")
            .await,
        422,
        Some("body"),
    )
    .await;
    // JPEG bytes declared as PNG.
    assert_problem(app.upload(jpeg(8, 8), "image/png").await, 422, Some("body")).await;
    // Not an image type at all.
    assert_problem(app.upload(png(8, 8, 0), "text/plain").await, 415, None).await;
    assert_problem(app.upload(png(8, 8, 0), "").await, 415, None).await;
    // Empty body.
    assert_problem(app.upload(Vec::new(), "image/png").await, 422, Some("body")).await;
    // Too many pixels a side.
    assert_problem(
        app.upload(png(101, 10, 0), "image/png").await,
        422,
        Some("body"),
    )
    .await;
    // Too many bytes.
    let big: Vec<u8> = (0..30_000u32).map(|i| (i * 7919 % 251) as u8).collect();
    let r = app
        .one_shot(reqwest::Method::POST, "/api/images")
        .header("content-type", "image/png")
        .body(big)
        .send()
        .await
        .unwrap();
    assert_problem(r, 413, None).await;

    assert_eq!(app.count("/api/images").await, 0);
    app.assert_alive().await;
    // And a good one still works.
    app.upload_png(png(10, 10, 1)).await;
}

#[tokio::test]
async fn unknown_image_is_404_and_bad_list_params_are_400() {
    let app = spawn_app().await;
    assert_problem(
        app.get("/api/images/img_nope").send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_problem(
        app.get("/api/images?limit=0").send().await.unwrap(),
        400,
        Some("limit"),
    )
    .await;
    assert_problem(
        app.get("/api/images?limit=abc").send().await.unwrap(),
        400,
        None,
    )
    .await;
    assert_problem(
        app.get("/api/images?cursor=zzz").send().await.unwrap(),
        400,
        Some("cursor"),
    )
    .await;
}
