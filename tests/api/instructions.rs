//! `/api/instructions`: create, read, list with pagination, replace, delete, and bad input.

use serde_json::{Value, json};

use crate::helpers::*;

#[tokio::test]
async fn instructions_crud_and_pagination() {
    let app = spawn_app().await;
    let image = app.upload_png(png(64, 48, 1)).await;

    let r = app
        .post_json("/api/instructions", &instruction_body(&image, "first"))
        .await;
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/api/instructions/{id}"));
    assert_eq!(created["title"], "first");
    assert_eq!(created["strokes"][0]["kind"], "arrow");
    assert_eq!(created["texts"][0]["text"], "push");

    let got = app.get_json(&location).await;
    assert_eq!(got, created);

    // Replace it.
    let mut body = instruction_body(&image, "renamed");
    body["strokes"][0]["kind"] = json!("line");
    let r = app.put(&location).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let updated: Value = r.json().await.unwrap();
    assert_eq!(updated["title"], "renamed");
    assert_eq!(updated["strokes"][0]["kind"], "line");
    assert_eq!(app.get_json(&location).await["title"], "renamed");

    // Pagination: 7 in all, pages of 3, newest first, no repeats.
    for i in 0..6 {
        let r = app
            .post_json(
                "/api/instructions",
                &instruction_body(&image, &format!("n{i}")),
            )
            .await;
        assert_eq!(r.status(), 201);
    }
    let p1 = app.get_json("/api/instructions?limit=3").await;
    assert_eq!(p1["items"].as_array().unwrap().len(), 3);
    assert_eq!(p1["items"][0]["title"], "n5");
    let c1 = p1["next_cursor"].as_str().unwrap();
    let p2 = app
        .get_json(&format!("/api/instructions?limit=3&cursor={c1}"))
        .await;
    assert_eq!(p2["items"].as_array().unwrap().len(), 3);
    let c2 = p2["next_cursor"].as_str().unwrap();
    let p3 = app
        .get_json(&format!("/api/instructions?limit=3&cursor={c2}"))
        .await;
    assert_eq!(p3["items"].as_array().unwrap().len(), 1);
    assert!(p3["next_cursor"].is_null());
    assert_eq!(p3["items"][0]["id"], id.as_str());

    // Delete it.
    let r = app.delete(&location).send().await.unwrap();
    assert_eq!(r.status(), 204);
    assert_problem(app.get(&location).send().await.unwrap(), 404, None).await;
    assert_problem(app.delete(&location).send().await.unwrap(), 404, None).await;
    assert_eq!(app.count("/api/instructions").await, 6);
}

#[tokio::test]
async fn bad_instructions_get_field_problems_and_nothing_is_written() {
    let app = spawn_app().await;
    let image = app.upload_png(png(64, 48, 1)).await;
    let good = instruction_body(&image, "good");

    // Malformed JSON and wrong content type.
    let r = app
        .post("/api/instructions")
        .header("content-type", "application/json")
        .body("{\"title\": ")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, None).await;
    let r = app
        .post("/api/instructions")
        .body(good.to_string())
        .send()
        .await
        .unwrap();
    assert_problem(r, 415, None).await;

    let cases: Vec<(Value, &str)> = vec![
        (json!({"title": 5, "image_id": image}), "title"),
        (json!({"image_id": image}), "."),
        (
            {
                let mut b = good.clone();
                b["strokes"] = json!("nope");
                b
            },
            "strokes",
        ),
        (
            {
                let mut b = good.clone();
                b["strokes"][0]["kind"] = json!("spiral");
                b
            },
            "strokes[0].kind",
        ),
        (
            {
                let mut b = good.clone();
                b["strokes"][0]["color"] = json!("red");
                b
            },
            "strokes[0].color",
        ),
        (
            {
                let mut b = good.clone();
                b["strokes"][0]["points"] = json!([[1.0, 2.0]]);
                b
            },
            "strokes[0].points",
        ),
        (
            {
                let mut b = good.clone();
                b["strokes"][0]["points"] = json!([[1.0, 2.0], [500.0, 2.0]]);
                b
            },
            "strokes[0].points[1]",
        ),
        (
            {
                let mut b = good.clone();
                b["strokes"][0]["points"] = json!([[1.0, "x"], [5.0, 2.0]]);
                b
            },
            "strokes[0].points[0][1]",
        ),
        (
            {
                let mut b = good.clone();
                b["texts"][0]["text"] = json!("  ");
                b
            },
            "texts[0].text",
        ),
        (
            {
                let mut b = good.clone();
                b["texts"][0]["text"] = json!("x".repeat(501));
                b
            },
            "texts[0].text",
        ),
        (
            {
                let mut b = good.clone();
                b["title"] = json!("");
                b
            },
            "title",
        ),
        (
            {
                let mut b = good.clone();
                b["image_id"] = json!("img_missing");
                b
            },
            "image_id",
        ),
        (
            {
                let mut b = good.clone();
                b["surprise"] = json!(1);
                b
            },
            ".",
        ),
    ];
    for (body, field) in cases {
        let r = app.post_json("/api/instructions", &body).await;
        let p = if field == "." {
            assert_problem(r, 422, None).await
        } else {
            assert_problem(r, 422, Some(field)).await
        };
        assert!(p["detail"].as_str().unwrap().len() > 5, "{p}");
    }

    // Oversized body (the JSON limit is 2 MiB by default).
    let huge = json!({"title": "x".repeat(3 * 1024 * 1024), "image_id": image});
    let r = app
        .one_shot(reqwest::Method::POST, "/api/instructions")
        .json(&huge)
        .send()
        .await
        .unwrap();
    assert_problem(r, 413, None).await;

    assert_eq!(app.count("/api/instructions").await, 0);

    // A good one, then bad updates leave it untouched.
    let r = app.post_json("/api/instructions", &good).await;
    let created: Value = r.json().await.unwrap();
    let path = format!("/api/instructions/{}", created["id"].as_str().unwrap());
    let mut bad = good.clone();
    bad["strokes"][0]["points"] = json!([[1.0, 1.0]]);
    bad["title"] = json!("changed");
    assert_problem(
        app.put(&path).json(&bad).send().await.unwrap(),
        422,
        Some("strokes[0].points"),
    )
    .await;
    assert_eq!(app.get_json(&path).await["title"], "good");
    assert_problem(
        app.put("/api/instructions/ins_nope")
            .json(&good)
            .send()
            .await
            .unwrap(),
        404,
        None,
    )
    .await;
    assert_problem(
        app.get("/api/instructions/ins_nope").send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_problem(
        app.get("/api/instructions?cursor=djE6eA")
            .send()
            .await
            .unwrap(),
        400,
        Some("cursor"),
    )
    .await;
    assert_problem(
        app.get("/api/instructions?limit=1000")
            .send()
            .await
            .unwrap(),
        400,
        Some("limit"),
    )
    .await;
    assert_eq!(app.count("/api/instructions").await, 1);
    app.assert_alive().await;
}
