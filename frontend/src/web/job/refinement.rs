//! The refinement panel of the job page: start a run (task and online steps; the rest takes the
//! server's defaults), follow the latest run by polling while it goes on, draw its learning
//! curve and rates, cancel it, and download its policy and dataset. What to show comes from
//! [`crate::job_page::refinement`].

use std::cell::Cell;

use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlAnchorElement, HtmlElement, HtmlInputElement};

use super::{current, input_value, job_path, model};
use crate::api::{Page, Refinement};
use crate::job_page::JobPageModel;
use crate::job_page::refinement::{curve_svg, rates_line, request, task_of_scene, title};
use crate::web::{dom, http};

thread_local! {
    /// The run on screen (its number), so an older poll loop stops when another run is shown.
    static SHOWN: Cell<Option<u32>> = const { Cell::new(None) };
}

pub(super) fn init() {
    dom::on_id("refine-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        spawn_local(start());
    });
    dom::on_id("refine-cancel", "click", |_: web_sys::Event| {
        spawn_local(cancel())
    });
    for id in ["refine-policy", "refine-dataset"] {
        dom::on_id(id, "click", on_download);
    }
}

/// A new job on screen: nothing of the previous job's runs stays.
pub(super) fn reset() {
    SHOWN.with(|s| s.set(None));
    dom::set_hidden("refine-run", true);
    for id in ["refine-form-message", "refine-download-message"] {
        dom::set_text(id, "");
    }
}

/// Once the plan is on screen: the task its scene implies, and the job's latest run.
pub(super) async fn load(scene_name: &str, generation: u32) {
    if let Some(input) = dom::by_id::<HtmlInputElement>("refine-task") {
        input.set_value(&task_of_scene(scene_name).unwrap_or_default());
    }
    match http::get::<Page<Refinement>>(&job_path("/refinements?limit=1")).await {
        Ok(page) => {
            if let Some(r) = page.items.into_iter().next()
                && current(generation)
            {
                follow(r, generation).await;
            }
        }
        Err(e) => dom::set_text(
            "refine-form-message",
            &format!("The job's refinements could not be loaded: {e}"),
        ),
    }
}

/// Shows `r` and, while it runs, reads it again every second and a half.
async fn follow(mut r: Refinement, generation: u32) {
    let n = r.n;
    SHOWN.with(|s| s.set(Some(n)));
    loop {
        render(&r);
        if r.is_finished() {
            return;
        }
        dom::sleep(1500).await;
        if !current(generation) || SHOWN.with(Cell::get) != Some(n) {
            return;
        }
        match http::get::<Refinement>(&run_path(n, "")).await {
            Ok(next) => r = next,
            Err(e) => dom::set_text("refine-error", &e.message),
        }
    }
}

fn run_path(n: u32, rest: &str) -> String {
    job_path(&format!("/refinements/{n}{rest}"))
}

fn render(r: &Refinement) {
    dom::set_hidden("refine-run", false);
    if let Some(run) = dom::by_id::<HtmlElement>("refine-run") {
        dom::set_attr(&run, "data-status", &r.status);
        dom::set_attr(&run, "data-n", &r.n.to_string());
    }
    if let Some(badge) = dom::by_id::<HtmlElement>("refine-status") {
        badge.set_text_content(Some(&r.status));
        badge.set_class_name(&format!("badge badge-{}", r.status));
    }
    dom::set_text("refine-title", &title(r));
    dom::set_hidden("refine-cancel", r.is_finished());
    if let Some(bar) = dom::by_id::<HtmlElement>("refine-progress-bar") {
        dom::set_style(
            &bar,
            "width",
            &format!("{:.1}%", (r.progress * 100.0).clamp(0.0, 100.0)),
        );
    }
    dom::set_text("refine-message", r.message.as_deref().unwrap_or(""));
    dom::set_text("refine-error", r.error.as_deref().unwrap_or(""));
    if let Some(curve) = dom::by_id::<HtmlElement>("refine-curve") {
        curve.set_inner_html(&curve_svg(r));
    }
    dom::set_text("refine-rates", &rates_line(r));
    for (id, url, file) in [
        ("refine-policy", &r.policy_url, "policy.safetensors"),
        ("refine-dataset", &r.dataset_url, "dataset.npz"),
    ] {
        let Some(a) = dom::by_id::<HtmlAnchorElement>(id) else {
            continue;
        };
        match url {
            Some(url) => {
                a.set_href(url);
                dom::set_attr(&a, "download", file);
                a.set_hidden(false);
            }
            None => {
                dom::remove_attr(&a, "href");
                a.set_hidden(true);
            }
        }
    }
}

async fn start() {
    let body = match request(&input_value("refine-task"), &input_value("refine-steps")) {
        Ok(body) => body,
        Err(e) => {
            dom::set_text("refine-form-message", &e);
            return;
        }
    };
    let generation = model(JobPageModel::generation);
    dom::set_text("refine-form-message", "Starting…");
    match http::post::<Refinement, _>(&job_path("/refinements"), &body).await {
        Ok(r) => {
            dom::set_text(
                "refine-form-message",
                &format!("Refinement {} queued.", r.n),
            );
            if current(generation) {
                follow(r, generation).await;
            }
        }
        Err(e) => dom::set_text("refine-form-message", &format!("Not started: {e}")),
    }
}

async fn cancel() {
    let Some(n) = SHOWN.with(Cell::get) else {
        return;
    };
    match http::call("POST", &run_path(n, "/cancel"), http::Body::None).await {
        Ok(text) => {
            if let Ok(r) = serde_json::from_str::<Refinement>(&text) {
                render(&r);
            }
        }
        Err(e) => dom::set_text("refine-error", &format!("Not cancelled: {e}")),
    }
}

/// A plain link cannot carry the bearer token; with one, fetch and save the bytes.
fn on_download(e: web_sys::Event) {
    let Some(a) = e
        .current_target()
        .and_then(|t| t.dyn_into::<HtmlAnchorElement>().ok())
    else {
        return;
    };
    if http::token().is_none() {
        return;
    }
    let Some(href) = a.get_attribute("href") else {
        return;
    };
    e.prevent_default();
    let file = a
        .get_attribute("download")
        .unwrap_or_else(|| "download".into());
    spawn_local(async move {
        dom::set_text("refine-download-message", "Downloading…");
        let message = match http::download(&href, &file).await {
            Ok(name) => format!("Downloaded {name}."),
            Err(e) => format!("Not downloaded: {e}"),
        };
        dom::set_text("refine-download-message", &message);
    });
}
