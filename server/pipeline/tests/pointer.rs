//! The built-in pointer on the fixtures' pointing.json targets: for every seed of every task,
//! the keypoints the built-in reasoner names are pointed in both views and scored against the
//! target they stand for. Which target a keypoint stands for is read off the demo image: the
//! target whose pixel there is nearest to the keypoint's exemplar (test knowledge, the scoring
//! key; the pointer never sees it).

mod common;

use common::*;
use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::PlanOptions;
use crossinstruct_pipeline::backend::{Context, Pointer, Reasoner};
use crossinstruct_pipeline::load_job_input;
use crossinstruct_pipeline::pointing::BuiltinPointer;
use crossinstruct_pipeline::reasoning::BuiltinReasoner;

#[tokio::test]
async fn builtin_pointer_on_pointing_json() {
    let root = fixtures();
    let mut by_target: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for task in TASKS {
        let demo = pointing_targets(task, "demo/instruction.png");
        for seed in SEEDS {
            let input = load_job_input(
                &[root.join(task).join("demo/instruction.json")],
                &root.join(task).join(seed).join("scene.json"),
                Mode::Crossinstruct,
                PlanOptions::default(),
            )
            .unwrap();
            let sink = Sink::default();
            let ctx = Context::new(&input, &sink).unwrap();
            let reasoning = BuiltinReasoner.reason(&ctx).await.unwrap();
            let pointed = BuiltinPointer
                .point(&ctx, &reasoning.keypoints)
                .await
                .unwrap();
            for (k, spec) in reasoning.keypoints.iter().enumerate() {
                let Some(at) = pointed.exemplar_uv[k].or(spec.hints.instruction_uv) else {
                    continue;
                };
                // The target drawn at this keypoint, if one is (a point drawn in the air is none).
                let Some((label, _, _)) = demo
                    .iter()
                    .filter(|t| dist2(t.1, at) <= t.2 + 6.0)
                    .min_by(|a, b| dist2(a.1, at).total_cmp(&dist2(b.1, at)))
                else {
                    continue;
                };
                for v in 0..2 {
                    let image = format!("{seed}/view{v}.png");
                    let Some((_, truth, radius)) = pointing_targets(task, &image)
                        .into_iter()
                        .find(|t| &t.0 == label)
                    else {
                        continue;
                    };
                    let hit = pointed.pixels[k][v].is_some_and(|p| dist2(p.uv, truth) <= radius);
                    let e = by_target.entry(format!("{task} / {label}")).or_default();
                    e.0 += usize::from(hit);
                    e.1 += 1;
                    if v == 0 {
                        let e = by_target
                            .entry(format!("{task} / {label} (view 0)"))
                            .or_default();
                        e.0 += usize::from(hit);
                        e.1 += 1;
                    }
                    println!(
                        "{task:<24} {image:<16} {label:<46} {} {:?} truth {truth:?} r {radius}",
                        if hit { "hit " } else { "MISS" },
                        pointed.pixels[k][v].map(|p| p.uv)
                    );
                }
            }
        }
    }
    let (hits, total) = by_target
        .iter()
        .filter(|(k, _)| !k.ends_with("(view 0)"))
        .fold((0, 0), |a, (_, b)| (a.0 + b.0, a.1 + b.1));
    for (k, (h, t)) in &by_target {
        println!("{k:<70} {h}/{t}");
    }
    println!("built-in pointer: {hits}/{total} targets hit");
    // What the sketches act on — the button the arrow presses, the plate and the mug they
    // circle — is found in both views of every seed, the arm and gripper in view notwithstanding
    // (the button and the arm are both red). The window's handle, which these layouts leave
    // where it was drawn, is found in the view the instruction was drawn from every time; seen
    // from the side (view 1) its bar is only reported.
    for object in [
        "button-press-topdown-v3 / the red button",
        "plate-slide-v3 / the plate",
        "coffee-push-v3 / the mug",
    ] {
        let (h, t) = by_target.get(object).copied().unwrap_or_default();
        assert!(t > 0 && h == t, "{object}: {h}/{t}");
    }
    let (h, t) = by_target
        .get("window-close-v3 / the window handle (view 0)")
        .copied()
        .unwrap_or_default();
    assert!(t == 3 && h == 3, "window handle in view 0: {h}/{t}");
    assert!(hits * 10 >= total * 8, "{hits}/{total}");
}
