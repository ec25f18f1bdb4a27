//! The optional API token.

use crate::helpers::*;

#[tokio::test]
async fn with_a_token_the_api_needs_it_and_health_stays_open() {
    let app = spawn_with(Options {
        token: Some("s3cret-token".into()),
        ..Options::default()
    })
    .await;
    // Right token: fine.
    let r = app.get("/api/instructions").send().await.unwrap();
    assert_eq!(r.status(), 200);
    // No token, wrong token, wrong scheme: 401 problems.
    let none = app
        .client
        .get(app.url("/api/instructions"))
        .send()
        .await
        .unwrap();
    assert_eq!(none.headers()["www-authenticate"], "Bearer");
    assert_problem(none, 401, None).await;
    let wrong = app
        .client
        .get(app.url("/api/jobs"))
        .bearer_auth("not-it")
        .send()
        .await
        .unwrap();
    assert_problem(wrong, 401, None).await;
    let basic = app
        .client
        .post(app.url("/api/images"))
        .header("authorization", "Basic czNjcmV0LXRva2Vu")
        .header("content-type", "image/png")
        .body(png(4, 4, 0))
        .send()
        .await
        .unwrap();
    assert_problem(basic, 401, None).await;
    // Nothing was stored by the refused upload.
    assert_eq!(app.count("/api/images").await, 0);
    // Health needs no token.
    let h = app.client.get(app.url("/api/health")).send().await.unwrap();
    assert_eq!(h.status(), 200);
    // The token never reaches the log.
    let log = std::fs::read_to_string(app.dir.path().join("server.log")).unwrap_or_default();
    assert!(!log.contains("s3cret-token"));
}
