//! The job page's refinement panel, free of browser APIs: the request the form makes, the task
//! a simulator scene implies, the learning curve as SVG markup and the lines of text beside it.
//! The web layer (`web::job::refinement`) only reads the form, calls the API and sets what these
//! functions return.

use crate::api::Refinement;

/// The task of a scene `crossinstruct sim scene` made (`meta-world <task> seed <seed>`).
pub fn task_of_scene(name: &str) -> Option<String> {
    let rest = name.strip_prefix("meta-world ")?;
    let (task, seed) = rest.split_once(" seed ")?;
    seed.parse::<u64>().ok()?;
    Some(task.to_string())
}

/// The body of `POST /api/jobs/{id}/refinements` from the form's fields: an empty task lets the
/// server take the scene's; steps must be a whole number ≥ 1.
pub fn request(task: &str, steps: &str) -> Result<serde_json::Value, String> {
    let mut body = serde_json::Map::new();
    let task = task.trim();
    if !task.is_empty() {
        body.insert("task".into(), task.into());
    }
    let steps = steps.trim();
    if !steps.is_empty() {
        match steps.parse::<u64>() {
            Ok(n) if n >= 1 => {
                body.insert("steps".into(), n.into());
            }
            _ => {
                return Err(format!(
                    "Online steps must be a whole number ≥ 1, not {steps:?}."
                ));
            }
        }
    }
    Ok(serde_json::Value::Object(body))
}

/// How each method is drawn and named.
const SERIES: [(&str, &str, &str); 4] = [
    ("td3_bc", "TD3+BC", "#4f8cff"),
    ("td3", "TD3 from scratch", "#ff9f43"),
    ("open_loop", "open-loop plan", "#9aa4b2"),
    ("bc", "BC", "#7bd389"),
];

fn label(method: &str) -> &str {
    SERIES
        .iter()
        .find(|(m, _, _)| *m == method)
        .map_or(method, |(_, l, _)| l)
}

/// The learning curve: success rate on the held-back layouts against online steps, TD3+BC and
/// TD3 as lines with a dot per evaluation, the open-loop plan and BC (measured once) as
/// horizontal dashed lines, with a legend.
pub fn curve_svg(r: &Refinement) -> String {
    let (w, h) = (480.0, 220.0);
    let (left, right, top, bottom) = (40.0, 470.0, 12.0, 190.0);
    let max_steps = r.settings.steps.max(1) as f64;
    let x = |steps: u64| left + (right - left) * (steps as f64 / max_steps).clamp(0.0, 1.0);
    let y = |rate: f64| bottom - (bottom - top) * rate.clamp(0.0, 1.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w} {h}\" width=\"{w}\" height=\"{h}\" role=\"img\" aria-label=\"learning curve\">"
    );
    for tick in [0.0, 0.5, 1.0] {
        svg.push_str(&format!(
            "<line x1=\"{left}\" x2=\"{right}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#3a4150\" stroke-width=\"1\"/>\
             <text x=\"{tx}\" y=\"{ty:.1}\" font-size=\"10\" fill=\"#9aa4b2\" text-anchor=\"end\">{p:.0}%</text>",
            y = y(tick),
            tx = left - 4.0,
            ty = y(tick) + 3.0,
            p = tick * 100.0
        ));
    }
    svg.push_str(&format!(
        "<text x=\"{left}\" y=\"{by}\" font-size=\"10\" fill=\"#9aa4b2\">0</text>\
         <text x=\"{right}\" y=\"{by}\" font-size=\"10\" fill=\"#9aa4b2\" text-anchor=\"end\">{steps} online steps</text>",
        by = bottom + 14.0,
        steps = r.settings.steps
    ));
    let mut legend = Vec::new();
    for (method, name, colour) in SERIES {
        let points: Vec<_> = r.curve.iter().filter(|p| p.method == method).collect();
        let Some(last) = points.last() else { continue };
        if matches!(method, "open_loop" | "bc") {
            svg.push_str(&format!(
                "<line class=\"series series-{method}\" data-method=\"{method}\" data-rate=\"{rate}\" x1=\"{left}\" x2=\"{right}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"{colour}\" stroke-width=\"2\" stroke-dasharray=\"6 4\"/>",
                rate = last.success_rate,
                y = y(last.success_rate)
            ));
        } else {
            let coords: Vec<String> = points
                .iter()
                .map(|p| format!("{:.1},{:.1}", x(p.env_steps), y(p.success_rate)))
                .collect();
            svg.push_str(&format!(
                "<polyline class=\"series series-{method}\" data-method=\"{method}\" data-points=\"{n}\" points=\"{pts}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"/>",
                n = points.len(),
                pts = coords.join(" ")
            ));
            for c in &coords {
                let (cx, cy) = c.split_once(',').unwrap_or(("0", "0"));
                svg.push_str(&format!(
                    "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"3\" fill=\"{colour}\"/>"
                ));
            }
        }
        legend.push((name, colour, last.success_rate));
    }
    for (i, (name, colour, rate)) in legend.iter().enumerate() {
        let ly = top + 12.0 + 13.0 * i as f64;
        svg.push_str(&format!(
            "<text x=\"{lx}\" y=\"{ly}\" font-size=\"11\" fill=\"{colour}\">{name} {p:.0}%</text>",
            lx = left + 8.0,
            p = rate * 100.0
        ));
    }
    svg.push_str("</svg>");
    svg
}

fn layouts(n: usize) -> String {
    format!("{n} {}", if n == 1 { "layout" } else { "layouts" })
}

/// The rates once the run has succeeded, else the latest of each measured so far.
pub fn rates_line(r: &Refinement) -> String {
    let rates: Vec<(&str, f64)> = match &r.report {
        Some(report) => vec![
            ("open_loop", report.open_loop),
            ("bc", report.bc),
            ("td3", report.td3),
            ("td3_bc", report.td3_bc),
        ],
        None => ["open_loop", "bc", "td3", "td3_bc"]
            .into_iter()
            .filter_map(|m| {
                r.curve
                    .iter()
                    .rev()
                    .find(|p| p.method == m)
                    .map(|p| (m, p.success_rate))
            })
            .collect(),
    };
    if rates.is_empty() {
        return String::new();
    }
    let list: Vec<String> = rates
        .iter()
        .map(|(m, v)| format!("{} {:.0} %", label(m), v * 100.0))
        .collect();
    format!(
        "Success on {} held back: {}",
        layouts(r.settings.eval_seeds.len()),
        list.join(" · ")
    )
}

/// The heading of a run: which, on what, how far.
pub fn title(r: &Refinement) -> String {
    format!(
        "Refinement {} · {} · trained on {}, evaluated on {} held back · {} online steps",
        r.n,
        r.settings.task,
        layouts(r.settings.seeds.len()),
        layouts(r.settings.eval_seeds.len()),
        r.settings.steps
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{CurvePoint, RefinementReport, RefinementSettings};

    fn run(curve: &[(&str, u64, f64)], report: Option<RefinementReport>) -> Refinement {
        Refinement {
            job_id: "job_1".into(),
            n: 2,
            status: if report.is_some() {
                "succeeded"
            } else {
                "running"
            }
            .into(),
            progress: 0.5,
            message: None,
            error: None,
            settings: RefinementSettings {
                task: "sweep-into-v3".into(),
                steps: 10_000,
                seeds: (101..=110).collect(),
                eval_seeds: (201..=220).collect(),
            },
            curve: curve
                .iter()
                .map(|(m, s, r)| CurvePoint {
                    method: m.to_string(),
                    env_steps: *s,
                    success_rate: *r,
                })
                .collect(),
            report,
            policy_url: None,
            dataset_url: None,
        }
    }

    #[test]
    fn the_task_comes_from_a_simulator_scene_name_only() {
        assert_eq!(
            task_of_scene("meta-world sweep-into-v3 seed 0").as_deref(),
            Some("sweep-into-v3")
        );
        assert_eq!(task_of_scene("kitchen, left camera"), None);
        assert_eq!(task_of_scene("meta-world x seed y"), None);
    }

    #[test]
    fn the_form_sends_what_was_typed_and_refuses_bad_steps() {
        assert_eq!(request("", ""), Ok(serde_json::json!({})));
        assert_eq!(
            request(" reach-v3 ", "5000"),
            Ok(serde_json::json!({"task": "reach-v3", "steps": 5000}))
        );
        assert!(request("reach-v3", "0").is_err());
        assert!(request("reach-v3", "1e4").is_err());
    }

    #[test]
    fn the_curve_puts_each_evaluation_where_its_steps_and_rate_say() {
        let r = run(
            &[
                ("open_loop", 0, 0.55),
                ("bc", 0, 0.5),
                ("td3_bc", 0, 0.1),
                ("td3_bc", 5000, 0.2),
                ("td3_bc", 10_000, 1.0),
                ("td3", 5000, 0.0),
            ],
            None,
        );
        let svg = curve_svg(&r);
        // x runs 40..470 over 0..10000 steps, y 190..12 over 0..100 %.
        assert!(
            svg.contains("points=\"40.0,172.2 255.0,154.4 470.0,12.0\""),
            "{svg}"
        );
        assert!(svg.contains("data-method=\"td3\" data-points=\"1\" points=\"255.0,190.0\""));
        // The open loop is a dashed line at 55 %: y = 190 − 178 · 0.55 = 92.1.
        assert!(svg.contains("data-method=\"open_loop\" data-rate=\"0.55\""));
        assert!(svg.contains("y1=\"92.1\" y2=\"92.1\""));
        assert!(svg.contains("TD3+BC 100%"));
    }

    #[test]
    fn the_rates_are_the_latest_while_it_runs_and_the_report_once_done() {
        let running = run(
            &[
                ("open_loop", 0, 0.55),
                ("td3_bc", 0, 0.1),
                ("td3_bc", 5000, 0.3),
            ],
            None,
        );
        assert_eq!(
            rates_line(&running),
            "Success on 20 layouts held back: open-loop plan 55 % · TD3+BC 30 %"
        );
        let done = run(
            &[],
            Some(RefinementReport {
                open_loop: 0.55,
                bc: 0.5,
                td3: 0.0,
                td3_bc: 0.95,
            }),
        );
        assert_eq!(
            rates_line(&done),
            "Success on 20 layouts held back: open-loop plan 55 % · BC 50 % · TD3 from scratch 0 % · TD3+BC 95 %"
        );
        assert_eq!(rates_line(&run(&[], None)), "");
        assert!(
            title(&done).starts_with(
                "Refinement 2 · sweep-into-v3 · trained on 10 layouts, evaluated on 20"
            )
        );
    }
}
