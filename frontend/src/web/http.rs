//! The API client: `fetch` with the bearer token (asked for once, kept in localStorage),
//! problem+json errors turned into the server's own sentence, and downloads that need the token.

use std::cell::RefCell;
use std::collections::HashMap;

use serde::Serialize;
use serde::de::DeserializeOwned;
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;
use web_sys::{HtmlImageElement, Request, RequestInit, Response};

use super::dom;
use crate::api::Problem;

const TOKEN_KEY: &str = "crossinstruct.api_token";

/// A failed call: the HTTP status (0 when the network failed) and a sentence for a person.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: u16,
    pub message: String,
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

pub type ApiResult<T> = Result<T, ApiError>;

fn network(e: JsValue) -> ApiError {
    ApiError {
        status: 0,
        message: format!(
            "could not reach the server ({})",
            e.as_string()
                .or_else(|| js_sys::JSON::stringify(&e).ok().and_then(|s| s.as_string()))
                .unwrap_or_else(|| "network error".into())
        ),
    }
}

pub fn token() -> Option<String> {
    dom::window()
        .local_storage()
        .ok()
        .flatten()?
        .get_item(TOKEN_KEY)
        .ok()
        .flatten()
        .filter(|t| !t.is_empty())
}

/// Keeps `token` for every later request. Every request reads it back from the browser's
/// storage, so a browser that refuses to keep it (storage disabled or full) leaves the API
/// locked: the sentence to show says so.
pub fn set_token(token: &str) -> Result<(), String> {
    let refused = |why: String| {
        format!("The token could not be kept in this browser ({why}), so requests still lack it.")
    };
    let storage = match dom::window().local_storage() {
        Ok(Some(storage)) => storage,
        Ok(None) => return Err(refused("it keeps no storage for this page".into())),
        Err(e) => return Err(refused(js_message(&e))),
    };
    storage
        .set_item(TOKEN_KEY, token.trim())
        .map_err(|e| refused(js_message(&e)))
}

/// A thrown JavaScript value in words.
fn js_message(e: &JsValue) -> String {
    e.as_string()
        .or_else(|| js_sys::JSON::stringify(e).ok().and_then(|s| s.as_string()))
        .unwrap_or_else(|| "unknown error".into())
}

/// The body of a request.
pub enum Body<'a> {
    None,
    Json(String),
    /// Raw bytes with their content type (an image upload).
    Blob(&'a web_sys::Blob, String),
}

async fn send(method: &str, path: &str, body: Body<'_>) -> ApiResult<Response> {
    let init = RequestInit::new();
    init.set_method(method);
    let headers = web_sys::Headers::new().map_err(network)?;
    if let Some(t) = token() {
        headers
            .set("Authorization", &format!("Bearer {t}"))
            .map_err(network)?;
    }
    match body {
        Body::None => {}
        Body::Json(s) => {
            headers
                .set("Content-Type", "application/json")
                .map_err(network)?;
            init.set_body(&JsValue::from_str(&s));
        }
        Body::Blob(blob, content_type) => {
            headers
                .set("Content-Type", &content_type)
                .map_err(network)?;
            init.set_body(blob);
        }
    }
    init.set_headers(&headers);
    let request = Request::new_with_str_and_init(path, &init).map_err(network)?;
    let response: Response = JsFuture::from(dom::window().fetch_with_request(&request))
        .await
        .map_err(network)?
        .dyn_into()
        .map_err(network)?;
    if response.ok() {
        return Ok(response);
    }
    let status = response.status();
    let text = text_of(&response).await.unwrap_or_default();
    let problem: Problem = serde_json::from_str(&text).unwrap_or(Problem {
        status,
        ..Problem::default()
    });
    if status == 401 {
        ask_for_token();
    }
    Err(ApiError {
        status,
        message: problem.message(),
    })
}

async fn text_of(response: &Response) -> ApiResult<String> {
    let promise = response.text().map_err(network)?;
    Ok(JsFuture::from(promise)
        .await
        .map_err(network)?
        .as_string()
        .unwrap_or_default())
}

/// Calls the API and returns the body text.
pub async fn call(method: &str, path: &str, body: Body<'_>) -> ApiResult<String> {
    let response = send(method, path, body).await?;
    text_of(&response).await
}

fn parse<T: DeserializeOwned>(text: &str) -> ApiResult<T> {
    serde_json::from_str(text).map_err(|e| ApiError {
        status: 0,
        message: format!("the server's answer was not understood: {e}"),
    })
}

pub async fn get<T: DeserializeOwned>(path: &str) -> ApiResult<T> {
    parse(&call("GET", path, Body::None).await?)
}

pub async fn post<T: DeserializeOwned, B: Serialize>(path: &str, body: &B) -> ApiResult<T> {
    let json = serde_json::to_string(body).map_err(|e| ApiError {
        status: 0,
        message: e.to_string(),
    })?;
    parse(&call("POST", path, Body::Json(json)).await?)
}

pub async fn put<T: DeserializeOwned, B: Serialize>(path: &str, body: &B) -> ApiResult<T> {
    let json = serde_json::to_string(body).map_err(|e| ApiError {
        status: 0,
        message: e.to_string(),
    })?;
    parse(&call("PUT", path, Body::Json(json)).await?)
}

pub async fn upload_image(file: &web_sys::File) -> ApiResult<crate::api::Image> {
    let kind = match file.type_().as_str() {
        "" => "image/png".to_string(),
        t => t.to_string(),
    };
    parse(&call("POST", "/api/images", Body::Blob(file, kind)).await?)
}

thread_local! {
    static IMAGES: RefCell<HashMap<String, HtmlImageElement>> = RefCell::new(HashMap::new());
}

/// A stored image, loaded into an `<img>` (fetched with the token, shown from a blob URL, so it
/// works when the API needs authorisation). Cached for the page's lifetime.
pub async fn image(id: &str) -> ApiResult<HtmlImageElement> {
    if let Some(img) = IMAGES.with(|m| m.borrow().get(id).cloned()) {
        return Ok(img);
    }
    let response = send("GET", &format!("/api/images/{id}"), Body::None).await?;
    let blob: web_sys::Blob = JsFuture::from(response.blob().map_err(network)?)
        .await
        .map_err(network)?
        .dyn_into()
        .map_err(network)?;
    let url = web_sys::Url::create_object_url_with_blob(&blob).map_err(network)?;
    let img = HtmlImageElement::new().map_err(network)?;
    let loaded = js_sys::Promise::new(&mut |resolve, reject| {
        img.set_onload(Some(&resolve));
        img.set_onerror(Some(&reject));
    });
    img.set_src(&url);
    JsFuture::from(loaded).await.map_err(|_| ApiError {
        status: 0,
        message: format!("image {id} could not be decoded"),
    })?;
    img.set_onload(None);
    img.set_onerror(None);
    IMAGES.with(|m| m.borrow_mut().insert(id.to_string(), img.clone()));
    Ok(img)
}

/// Opens the token dialog (once per 401 burst); saving it reloads the current page's data.
pub fn ask_for_token() {
    if let Some(dialog) = dom::by_id::<web_sys::HtmlDialogElement>("token-dialog")
        && !dialog.open()
    {
        dom::open_modal(&dialog);
    }
}

/// Downloads `path` with the token, as a person clicking a link would: a plain link cannot send
/// the `Authorization` header, so the bytes are fetched here and saved from a blob URL under
/// the server's file name (or `fallback`).
pub async fn download(path: &str, fallback: &str) -> ApiResult<String> {
    let response = send("GET", path, Body::None).await?;
    let name = response
        .headers()
        .get("content-disposition")
        .ok()
        .flatten()
        .and_then(|h| crate::review::attachment_name(&h))
        .unwrap_or_else(|| fallback.to_string());
    let blob: web_sys::Blob = JsFuture::from(response.blob().map_err(network)?)
        .await
        .map_err(network)?
        .dyn_into()
        .map_err(network)?;
    let url = web_sys::Url::create_object_url_with_blob(&blob).map_err(network)?;
    let a: web_sys::HtmlAnchorElement = dom::create("a", "", "").unchecked_into();
    a.set_href(&url);
    a.set_download(&name);
    a.click();
    // Revoked later, not now: the browser reads the blob after the click returns. Revoking
    // only frees memory (the page's blobs go with it anyway), so a refusal is not news.
    dom::after_ms(60_000.0, move || {
        let _ = web_sys::Url::revoke_object_url(&url);
    });
    Ok(name)
}
