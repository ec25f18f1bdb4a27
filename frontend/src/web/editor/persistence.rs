//! Loading and saving instructions: the list of stored ones, opening one, starting a new one on
//! a stored or uploaded image (picker dialog, file input or drag-and-drop), save, save as a
//! copy, delete, and asking before unsaved work is thrown away.

use crossinstruct_core::domain::Sketch;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlDialogElement, HtmlElement, HtmlInputElement};

use super::{EditorPage, title_input, with};
use crate::api::{Image, Instruction, Page};
use crate::document::{Document, Editor};
use crate::web::{dom, http};

/// Wires the instruction buttons, the image picker and drag-and-drop, once.
pub(super) fn wire() {
    dom::on_id("new-instruction", "click", |_: web_sys::Event| {
        open_image_dialog()
    });
    dom::on_id("editor-empty", "click", |_: web_sys::Event| {
        open_image_dialog()
    });
    dom::on_id("save", "click", |_: web_sys::Event| {
        spawn_local(save(false))
    });
    dom::on_id("duplicate", "click", |_: web_sys::Event| {
        spawn_local(save(true))
    });
    dom::on_id("delete-instruction", "click", |_: web_sys::Event| {
        spawn_local(delete_current())
    });
    dom::on_id("instruction-title", "input", |_: web_sys::Event| {
        with(|p| p.sync_controls());
    });
    dom::on_id("image-dialog-close", "click", |_: web_sys::Event| {
        if let Some(d) = dom::by_id::<HtmlDialogElement>("image-dialog") {
            d.close();
        }
    });
    dom::on_id("image-upload", "change", |e: web_sys::Event| {
        let file = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.files())
            .and_then(|f| f.get(0));
        if let Some(file) = file {
            spawn_local(upload_and_start(file));
        }
    });
    // Drag-and-drop an image onto the canvas (or the picker) to start an instruction.
    for id in ["editor-wrap", "image-dialog"] {
        dom::on_id(id, "dragover", |e: web_sys::DragEvent| {
            e.prevent_default();
        });
        dom::on_id(id, "drop", |e: web_sys::DragEvent| {
            e.prevent_default();
            let file = e
                .data_transfer()
                .and_then(|d| d.files())
                .and_then(|f| f.get(0));
            if let Some(file) = file {
                spawn_local(upload_and_start(file));
            }
        });
    }
}

impl EditorPage {
    /// Shows `doc` over the image `image_id`.
    fn load(&mut self, doc: Document, image_id: String, instruction: Option<(String, String)>) {
        let (id, title) = instruction.unzip();
        self.editor = Editor {
            tool: self.editor.tool,
            style: self.editor.style,
            ..Editor::new(doc)
        };
        self.instruction_id = id;
        self.saved_title = title.clone().unwrap_or_default();
        if let Some(input) = title_input() {
            input.set_value(&title.unwrap_or_else(|| "Untitled instruction".into()));
        }
        if self.instruction_id.is_none() {
            self.saved_title = String::new(); // a new instruction is unsaved until saved
        }
        self.image = None;
        self.image_id = Some(image_id.clone());
        self.fit_pending = true;
        self.loads += 1;
        spawn_local(async move {
            match http::image(&image_id).await {
                Ok(img) => {
                    with(|p| {
                        if p.image_id.as_deref() == Some(&image_id) {
                            p.image = Some(img);
                            p.request_draw();
                        }
                    });
                }
                Err(e) => dom::error(&format!("The image could not be loaded: {e}")),
            }
        });
        self.request_draw();
    }
}

pub(super) async fn open(id: String) {
    match http::get::<Instruction>(&format!("/api/instructions/{id}")).await {
        Ok(ins) => {
            let (w, h) = match http::image(&ins.image_id).await {
                Ok(img) => (img.natural_width(), img.natural_height()),
                Err(e) => {
                    dom::error(&format!("The instruction's image could not be loaded: {e}"));
                    return;
                }
            };
            let doc = Document::from_sketch(
                f64::from(w),
                f64::from(h),
                Sketch {
                    strokes: ins.strokes,
                    texts: ins.texts,
                },
            );
            with(|p| p.load(doc, ins.image_id, Some((ins.id, ins.title))));
            dom::status("", "info");
        }
        Err(e) => dom::error(&format!("The instruction could not be opened: {e}")),
    }
}

pub(super) async fn refresh_list() {
    let Some(list) = dom::by_id::<HtmlElement>("instruction-list") else {
        return;
    };
    match http::get::<Page<Instruction>>("/api/instructions?limit=100").await {
        Ok(page) => {
            dom::clear(&list);
            if page.items.is_empty() {
                dom::append(&list, &dom::create("li", "muted", "No instructions yet."));
            }
            let current = with(|p| p.instruction_id.clone()).flatten();
            for ins in page.items {
                let li = dom::create("li", "", "");
                let a: HtmlElement = dom::create("a", "", &ins.title);
                dom::set_attr(&a, "href", &format!("#/editor/{}", ins.id));
                dom::set_attr(&a, "data-id", &ins.id);
                if current.as_deref() == Some(ins.id.as_str()) {
                    dom::set_class(&a, "current", true);
                }
                let meta = dom::create(
                    "span",
                    "muted small",
                    &format!("{} strokes · {} labels", ins.strokes.len(), ins.texts.len()),
                );
                dom::append(&li, &a);
                dom::append(&li, &meta);
                dom::append(&list, &li);
            }
        }
        Err(e) => dom::error(&format!("Instructions could not be listed: {e}")),
    }
}

fn plural(n: usize, word: &str) -> String {
    if n == 1 {
        format!("1 {word}")
    } else {
        format!("{n} {word}s")
    }
}

/// The picker of stored images (with an upload field) for a new instruction.
fn open_image_dialog() {
    if !confirm_discard() {
        return;
    }
    let Some(dialog) = dom::by_id::<HtmlDialogElement>("image-dialog") else {
        return;
    };
    dom::open_modal(&dialog);
    spawn_local(fill_image_grid());
}

/// The stored images as thumbnails, each starting a new instruction when clicked.
async fn fill_image_grid() {
    let Some(grid) = dom::by_id::<HtmlElement>("image-grid") else {
        return;
    };
    dom::clear(&grid);
    match http::get::<Page<Image>>("/api/images?limit=50").await {
        Ok(page) => {
            if page.items.is_empty() {
                dom::append(
                    &grid,
                    &dom::create("p", "muted", "No stored images yet: upload one."),
                );
            }
            for img in page.items {
                let button = dom::create("button", "thumb", "");
                dom::set_attr(&button, "type", "button");
                dom::set_attr(&button, "data-image-id", &img.id);
                dom::set_attr(&button, "title", &format!("{}×{}", img.width, img.height));
                let caption =
                    dom::create("span", "small", &format!("{}×{}", img.width, img.height));
                dom::append(&grid, &button);
                let (id, w, h) = (img.id.clone(), img.width, img.height);
                dom::on(&button, "click", move |_: web_sys::Event| {
                    start_new(id.clone(), w, h);
                });
                let b2 = button.clone();
                spawn_local(async move {
                    // A thumbnail that does not load leaves its size caption to pick by.
                    if let Ok(el) = http::image(&img.id).await
                        && let Ok(copy) = el.clone_node()
                    {
                        dom::prepend(&b2, &copy);
                    }
                });
                dom::append(&button, &caption);
            }
        }
        Err(e) => dom::append(&grid, &dom::create("p", "error", &e.message)),
    }
}

fn start_new(image_id: String, width: u32, height: u32) {
    if let Some(d) = dom::by_id::<HtmlDialogElement>("image-dialog") {
        d.close();
    }
    with(|p| {
        p.load(
            Document::new(f64::from(width), f64::from(height)),
            image_id,
            None,
        )
    });
    crate::web::set_route_quietly("#/editor");
}

async fn upload_and_start(file: web_sys::File) {
    if !confirm_discard() {
        return;
    }
    dom::status("Uploading the image…", "info");
    match http::upload_image(&file).await {
        Ok(img) => {
            dom::status("Image uploaded. Draw on it, then save.", "ok");
            start_new(img.id, img.width, img.height);
        }
        Err(e) => dom::error(&format!("The image was not accepted: {e}")),
    }
}

/// Asks before throwing away unsaved work; true when there is none or the user agrees.
pub fn confirm_discard() -> bool {
    let dirty = with(|p| p.is_dirty()).unwrap_or(false);
    !dirty || dom::confirm("This instruction has unsaved changes. Discard them?")
}

async fn save(as_copy: bool) {
    let Some((body, id)) = with(|p| {
        let image_id = p.image_id.clone()?;
        let mut title = title_input().map(|t| t.value()).unwrap_or_default();
        if title.trim().is_empty() {
            title = "Untitled instruction".into();
        }
        if as_copy {
            title = format!("{title} (copy)");
        }
        Some((
            p.editor.doc.to_body(title.trim(), &image_id),
            p.instruction_id.clone(),
        ))
    })
    .flatten() else {
        return;
    };
    if as_copy && !confirm_discard() {
        return;
    }
    let result = match (&id, as_copy) {
        (Some(id), false) => {
            http::put::<Instruction, _>(&format!("/api/instructions/{id}"), &body).await
        }
        _ => http::post::<Instruction, _>("/api/instructions", &body).await,
    };
    match result {
        Ok(saved) => {
            with(|p| {
                p.editor.doc.mark_saved();
                p.saved_title = saved.title.clone();
                p.instruction_id = Some(saved.id.clone());
                if let Some(t) = title_input() {
                    t.set_value(&saved.title);
                }
                p.request_draw();
            });
            dom::status(
                &format!(
                    "Saved “{}” ({}, {}).",
                    saved.title,
                    plural(saved.strokes.len(), "stroke"),
                    plural(saved.texts.len(), "label")
                ),
                "ok",
            );
            crate::web::set_route_quietly(&format!("#/editor/{}", saved.id));
            refresh_list().await;
        }
        Err(e) => dom::error(&format!("Not saved: {e}")),
    }
}

async fn delete_current() {
    let Some(id) = with(|p| p.instruction_id.clone()).flatten() else {
        return;
    };
    if !dom::confirm("Delete this instruction? This cannot be undone.") {
        return;
    }
    match http::call(
        "DELETE",
        &format!("/api/instructions/{id}"),
        http::Body::None,
    )
    .await
    {
        Ok(_) => {
            with(|p| {
                p.editor = Editor {
                    tool: p.editor.tool,
                    style: p.editor.style,
                    ..Editor::default()
                };
                p.image = None;
                p.image_id = None;
                p.instruction_id = None;
                p.request_draw();
            });
            dom::status("Instruction deleted.", "ok");
            crate::web::set_route_quietly("#/editor");
            refresh_list().await;
        }
        Err(e) => dom::error(&format!("Not deleted: {e}")),
    }
}
