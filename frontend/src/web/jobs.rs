//! The jobs page: submit a job (instructions as examples, a scene, a mode) and the job list.

use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlElement, HtmlInputElement, HtmlSelectElement};

use super::{dom, http};
use crate::api::{Instruction, Job, JobRequest, Page, Scene};
use crossinstruct_core::plan::Mode;

pub fn init() {
    dom::on_id("job-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        spawn_local(submit());
    });
    dom::on_id("jobs-refresh", "click", |_: web_sys::Event| {
        spawn_local(refresh_list())
    });
}

pub fn show() {
    spawn_local(async {
        fill_form().await;
        refresh_list().await;
    });
}

/// Fills the submit form; the newest instruction and scene are preselected so a job is two
/// clicks away (check or keep the examples, press Plan).
async fn fill_form() {
    let (instructions, scenes) = (
        http::get::<Page<Instruction>>("/api/instructions?limit=100").await,
        http::get::<Page<Scene>>("/api/scenes?limit=100").await,
    );
    if let (Some(list), Ok(page)) = (dom::by_id::<HtmlElement>("job-instructions"), &instructions) {
        let checked: Vec<String> = checked_instructions();
        dom::clear(&list);
        if page.items.is_empty() {
            dom::append(
                &list,
                &dom::create("p", "muted", "No instructions yet: draw one first."),
            );
        }
        for (i, ins) in page.items.iter().enumerate() {
            let label = dom::create("label", "check", "");
            let input: HtmlInputElement = dom::create("input", "", "").unchecked_into();
            input.set_type("checkbox");
            input.set_value(&ins.id);
            input.set_name("instruction");
            input.set_checked(if checked.is_empty() {
                i == 0
            } else {
                checked.contains(&ins.id)
            });
            dom::append(&label, &input);
            dom::append(&label, &dom::create("span", "", &ins.title));
            dom::append(&list, &label);
        }
    }
    if let (Some(select), Ok(page)) = (dom::by_id::<HtmlSelectElement>("job-scene"), &scenes) {
        let keep = select.value();
        dom::clear(&select);
        for scene in &page.items {
            let option = dom::create(
                "option",
                "",
                &format!("{} ({} views)", scene.name, scene.views.len()),
            );
            dom::set_attr(&option, "value", &scene.id);
            dom::append(&select, &option);
        }
        if !keep.is_empty() && page.items.iter().any(|s| s.id == keep) {
            select.set_value(&keep);
        }
        if page.items.is_empty() {
            let option = dom::create("option", "", "No scenes yet: create one on the Scenes page");
            dom::set_attr(&option, "value", "");
            dom::append(&select, &option);
        }
    }
    for r in [instructions.err(), scenes.err()].into_iter().flatten() {
        dom::error(&r.message);
    }
}

fn checked_instructions() -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(nodes) = dom::document().query_selector_all("#job-instructions input:checked") {
        for i in 0..nodes.length() {
            if let Some(input) = nodes
                .item(i)
                .and_then(|n| n.dyn_into::<HtmlInputElement>().ok())
            {
                out.push(input.value());
            }
        }
    }
    out
}

async fn submit() {
    let instruction_ids = checked_instructions();
    let scene_id = dom::by_id::<HtmlSelectElement>("job-scene")
        .map(|s| s.value())
        .unwrap_or_default();
    let mode = match dom::by_id::<HtmlSelectElement>("job-mode")
        .map(|s| s.value())
        .as_deref()
    {
        Some("vlm_only") => Mode::VlmOnly,
        _ => Mode::Crossinstruct,
    };
    if instruction_ids.is_empty() {
        dom::error("Pick at least one instruction as an example.");
        return;
    }
    if scene_id.is_empty() {
        dom::error("Pick a scene to plan in.");
        return;
    }
    let body = JobRequest {
        instruction_ids,
        scene_id,
        mode,
    };
    match http::post::<Job, _>("/api/jobs", &body).await {
        Ok(job) => {
            dom::status("Job submitted.", "ok");
            dom::go(&format!("#/jobs/{}", job.id));
        }
        Err(e) => dom::error(&format!("The job was not accepted: {e}")),
    }
}

pub async fn refresh_list() {
    let Some(body) = dom::by_id::<HtmlElement>("job-rows") else {
        return;
    };
    match http::get::<Page<Job>>("/api/jobs?limit=50").await {
        Ok(page) => {
            dom::clear(&body);
            if page.items.is_empty() {
                let tr = dom::create("tr", "", "");
                let td = dom::create("td", "muted", "No jobs yet.");
                dom::set_attr(&td, "colspan", "6");
                dom::append(&tr, &td);
                dom::append(&body, &tr);
            }
            for job in page.items {
                let tr = dom::create("tr", &format!("job-{}", job.status), "");
                dom::set_attr(&tr, "data-job-id", &job.id);
                let link = dom::create("a", "", &job.id.chars().take(8).collect::<String>());
                dom::set_attr(&link, "href", &format!("#/jobs/{}", job.id));
                let td = dom::create("td", "", "");
                dom::append(&td, &link);
                dom::append(&tr, &td);
                dom::append(&tr, &dom::create("td", "badge-cell", &job.status));
                let stage = match (&job.error, &job.stage) {
                    (Some(e), _) if job.status == "failed" => e.clone(),
                    (_, Some(s)) => format!("{s} · {:.0}%", job.progress * 100.0),
                    _ => String::new(),
                };
                dom::append(&tr, &dom::create("td", "", &stage));
                let mode = match job.mode {
                    Mode::Crossinstruct => "CrossInstruct",
                    Mode::VlmOnly => "VLM only",
                };
                dom::append(&tr, &dom::create("td", "", mode));
                // Where the plan stands with its reviewers: r<latest revision> · status.
                let review = match (job.revision, &job.review_status) {
                    (Some(r), Some(status)) => format!("r{r} · {status}"),
                    _ => String::new(),
                };
                let cell = dom::create("td", "review-cell", &review);
                if let Some(status) = &job.review_status {
                    dom::set_attr(&cell, "data-review", status);
                }
                dom::append(&tr, &cell);
                dom::append(&tr, &dom::create("td", "muted small", &job.created_at));
                dom::append(&body, &tr);
            }
        }
        Err(e) => dom::error(&format!("Jobs could not be listed: {e}")),
    }
}
