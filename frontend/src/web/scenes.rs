//! The scenes page: create a scene from 2+ images and their calibrations (pasted or loaded from
//! a JSON file per view, checked here with core's camera model and then by the server), list the
//! stored scenes, and show any scene's cameras as frusta in a small 3D overview.

use std::cell::RefCell;

use crossinstruct_core::camera::{Camera, CameraCalibration};
use crossinstruct_core::domain::Workspace;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::{JsFuture, spawn_local};
use web_sys::{HtmlElement, HtmlInputElement, HtmlTextAreaElement};

use super::scene3d::{Content, Shared, View3d};
use super::{dom, http};
use crate::api::{Page, Scene, SceneBody, View};
use crate::forms::parse_workspace;

thread_local! {
    static OVERVIEW: RefCell<Option<Shared>> = const { RefCell::new(None) };
    /// Image ids of the views in the form, by row.
    static ROWS: RefCell<Vec<Option<String>>> = const { RefCell::new(Vec::new()) };
}

pub fn init() {
    if let Some(v) = View3d::attach("scene-3d") {
        OVERVIEW.with(|o| *o.borrow_mut() = Some(v));
    }
    dom::on_id("scene-add-view", "click", |_: web_sys::Event| add_row());
    for id in WORKSPACE_INPUTS {
        dom::on_id(id, "input", |_: web_sys::Event| preview_form());
    }
    dom::on_id("scene-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        spawn_local(create());
    });
    add_row();
    add_row();
}

pub fn show() {
    spawn_local(refresh_list());
    preview_form();
}

const WORKSPACE_INPUTS: [&str; 6] = [
    "ws-min-x", "ws-min-y", "ws-min-z", "ws-max-x", "ws-max-y", "ws-max-z",
];

/// The workspace box typed into the form (`Ok(None)` when left empty).
fn form_workspace() -> Result<Option<Workspace>, String> {
    let values = WORKSPACE_INPUTS.map(|id| {
        dom::by_id::<HtmlInputElement>(id)
            .map(|i| i.value())
            .unwrap_or_default()
    });
    parse_workspace([
        &values[0], &values[1], &values[2], &values[3], &values[4], &values[5],
    ])
}

/// Parses a calibration as the server will, with its message on failure.
fn parse_calibration(text: &str) -> Result<(CameraCalibration, Camera), String> {
    let calibration: CameraCalibration =
        serde_json::from_str(text).map_err(|e| format!("not a calibration: {e}"))?;
    let camera = Camera::from_calibration(&calibration).map_err(|e| e.to_string())?;
    Ok((calibration, camera))
}

fn add_row() {
    let Some(rows) = dom::by_id::<HtmlElement>("scene-views") else {
        return;
    };
    let index = ROWS.with(|r| {
        let mut r = r.borrow_mut();
        r.push(None);
        r.len() - 1
    });
    let row = dom::create("fieldset", "view-row", "");
    dom::set_attr(&row, "data-row", &index.to_string());
    dom::append(
        &row,
        &dom::create("legend", "", &format!("View {}", index + 1)),
    );
    image_field(&row, index);
    calibration_field(&row, index);
    dom::append(&rows, &row);
}

/// Row `index`'s image: a file input that uploads at once, and what became of the upload.
fn image_field(row: &HtmlElement, index: usize) {
    let image_label = dom::create("label", "", "Image ");
    let image: HtmlInputElement = dom::create("input", "", "").unchecked_into();
    image.set_type("file");
    image.set_accept("image/png,image/jpeg");
    image.set_id(&format!("scene-image-{index}"));
    dom::append(&image_label, &image);
    let image_state = dom::create("span", "small muted", "no image");
    image_state.set_id(&format!("scene-image-state-{index}"));
    dom::append(row, &image_label);
    dom::append(row, &image_state);
    dom::on(&image, "change", move |e: web_sys::Event| {
        let file = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.files())
            .and_then(|f| f.get(0));
        if let Some(file) = file {
            spawn_local(async move {
                dom::set_text(&format!("scene-image-state-{index}"), "uploading…");
                match http::upload_image(&file).await {
                    Ok(img) => {
                        ROWS.with(|r| {
                            if let Some(slot) = r.borrow_mut().get_mut(index) {
                                *slot = Some(img.id.clone());
                            }
                        });
                        dom::set_text(
                            &format!("scene-image-state-{index}"),
                            &format!("{}×{} uploaded", img.width, img.height),
                        );
                    }
                    Err(e) => dom::set_text(&format!("scene-image-state-{index}"), &e.message),
                }
            });
        }
    });
}

/// Row `index`'s calibration: pasted, or loaded from a JSON file, and checked as it changes.
fn calibration_field(row: &HtmlElement, index: usize) {
    let cal_label = dom::create("label", "block", "Calibration (paste JSON or load a file) ");
    let file: HtmlInputElement = dom::create("input", "", "").unchecked_into();
    file.set_type("file");
    file.set_accept("application/json,.json");
    dom::append(&cal_label, &file);
    dom::append(row, &cal_label);
    let text: HtmlTextAreaElement = dom::create("textarea", "calibration", "").unchecked_into();
    text.set_id(&format!("scene-calibration-{index}"));
    text.set_rows(5);
    text.set_placeholder(r#"{"width":640,"height":480,"fx":…,"fy":…,"cx":…,"cy":…,"world_from_camera":[[…4×4…]],"convention":"opencv"}"#);
    dom::append(row, &text);
    let check = dom::create("p", "small calibration-check", "");
    check.set_id(&format!("scene-calibration-check-{index}"));
    dom::append(row, &check);
    dom::on(&text, "input", move |_: web_sys::Event| preview_form());
    let t2 = text.clone();
    dom::on(&file, "change", move |e: web_sys::Event| {
        let file = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.files())
            .and_then(|f| f.get(0));
        if let Some(file) = file {
            let t2 = t2.clone();
            spawn_local(async move {
                if let Ok(v) = JsFuture::from(file.text()).await {
                    t2.set_value(&v.as_string().unwrap_or_default());
                    preview_form();
                }
            });
        }
    });
}

/// Checks each pasted calibration and shows the cameras parsed so far in the overview.
fn preview_form() {
    let n = ROWS.with(|r| r.borrow().len());
    let mut cameras = Vec::new();
    for i in 0..n {
        let text = dom::by_id::<HtmlTextAreaElement>(&format!("scene-calibration-{i}"))
            .map(|t| t.value())
            .unwrap_or_default();
        let id = format!("scene-calibration-check-{i}");
        if text.trim().is_empty() {
            dom::set_text(&id, "");
            continue;
        }
        match parse_calibration(&text) {
            Ok((c, cam)) => {
                dom::set_text(
                    &id,
                    &format!("✓ {}×{} camera, f = {:.0} px", c.width, c.height, c.fx),
                );
                if let Some(el) = dom::by_id::<HtmlElement>(&id) {
                    el.set_class_name("small calibration-check ok");
                }
                cameras.push(cam);
            }
            Err(e) => {
                dom::set_text(&id, &e);
                if let Some(el) = dom::by_id::<HtmlElement>(&id) {
                    el.set_class_name("small calibration-check error");
                }
            }
        }
    }
    // The box is drawn with the cameras, so a workspace in the wrong place shows at once.
    let workspace = match form_workspace() {
        Ok(w) => {
            dom::set_text(
                "scene-workspace-check",
                if w.is_some() {
                    "✓ drawn in the overview"
                } else {
                    ""
                },
            );
            w
        }
        Err(e) => {
            dom::set_text("scene-workspace-check", &e);
            None
        }
    };
    if !cameras.is_empty() {
        overview(Content {
            cameras,
            workspace,
            ..Content::default()
        });
    }
}

fn overview(content: Content) {
    if let Some(v) = OVERVIEW.with(|o| o.borrow().clone())
        && let Ok(mut v) = v.try_borrow_mut()
    {
        v.content = content;
        v.frame();
        v.draw();
    }
}

async fn create() {
    let name = dom::by_id::<HtmlInputElement>("scene-name")
        .map(|i| i.value().trim().to_string())
        .unwrap_or_default();
    let rows = ROWS.with(|r| r.borrow().clone());
    let mut views = Vec::new();
    for (i, image) in rows.iter().enumerate() {
        let text = dom::by_id::<HtmlTextAreaElement>(&format!("scene-calibration-{i}"))
            .map(|t| t.value())
            .unwrap_or_default();
        if image.is_none() && text.trim().is_empty() {
            continue; // an unused row
        }
        let Some(image_id) = image.clone() else {
            dom::set_text(
                "scene-form-message",
                &format!("View {}: choose its image.", i + 1),
            );
            return;
        };
        // The server checks the calibration too; parsing here only to build the body, so a bad
        // one is still sent and the server's sentence is shown.
        let camera: CameraCalibration = match serde_json::from_str(&text) {
            Ok(c) => c,
            Err(e) => {
                dom::set_text(
                    "scene-form-message",
                    &format!(
                        "View {}: the calibration is not valid JSON of a calibration: {e}",
                        i + 1
                    ),
                );
                return;
            }
        };
        views.push(View { image_id, camera });
    }
    let workspace = match form_workspace() {
        Ok(w) => w,
        Err(e) => {
            dom::set_text("scene-form-message", &e);
            return;
        }
    };
    let body = SceneBody {
        name: if name.is_empty() {
            "Untitled scene".into()
        } else {
            name
        },
        views,
        workspace,
    };
    match http::post::<Scene, _>("/api/scenes", &body).await {
        Ok(scene) => {
            dom::set_text(
                "scene-form-message",
                &format!("Scene “{}” created.", scene.name),
            );
            refresh_list().await;
            show_scene(&scene);
        }
        Err(e) => dom::set_text("scene-form-message", &format!("Not created: {e}")),
    }
}

async fn refresh_list() {
    let Some(list) = dom::by_id::<HtmlElement>("scene-list") else {
        return;
    };
    match http::get::<Page<Scene>>("/api/scenes?limit=100").await {
        Ok(page) => {
            dom::clear(&list);
            if page.items.is_empty() {
                dom::append(&list, &dom::create("li", "muted", "No scenes yet."));
            }
            for scene in page.items {
                let li = dom::create("li", "", "");
                let button = dom::create(
                    "button",
                    "link",
                    &format!("{} · {} views", scene.name, scene.views.len()),
                );
                dom::set_attr(&button, "type", "button");
                dom::on(&button, "click", move |_: web_sys::Event| {
                    show_scene(&scene)
                });
                dom::append(&li, &button);
                dom::append(&list, &li);
            }
        }
        Err(e) => dom::error(&format!("Scenes could not be listed: {e}")),
    }
}

fn show_scene(scene: &Scene) {
    dom::set_text("scene-overview-title", &scene.name);
    overview(Content {
        cameras: scene
            .views
            .iter()
            .filter_map(|v| Camera::from_calibration(&v.camera).ok())
            .collect(),
        workspace: scene.workspace,
        ..Content::default()
    });
    let Some(strip) = dom::by_id::<HtmlElement>("scene-thumbs") else {
        return;
    };
    dom::clear(&strip);
    for (i, v) in scene.views.iter().enumerate() {
        let figure = dom::create("figure", "thumb", "");
        let caption = dom::create("figcaption", "", &format!("View {}", i + 1));
        dom::set_style(&caption, "border-color", super::scene3d::view_color(i));
        dom::append(&strip, &figure);
        let (f2, id) = (figure.clone(), v.image_id.clone());
        dom::append(&figure, &caption);
        spawn_local(async move {
            if let Ok(img) = http::image(&id).await
                && let Ok(copy) = img.clone_node()
            {
                dom::prepend(&f2, &copy);
            }
        });
    }
}
