//! The built-in pointer on the fixtures' pointing.json targets: for every image of every task
//! (the demo instruction image and both views of each seed), the keypoints the built-in
//! reasoner names are pointed and scored against the target with the matching label. Which
//! pointing.json label a keypoint role stands for is test knowledge (the scoring key), not
//! something the pointer sees.

mod common;

use common::*;
use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::backend::{Context, Pointer, Reasoner};
use crossinstruct_pipeline::builtin::{BuiltinPointer, BuiltinReasoner};
use crossinstruct_pipeline::load_job_input;
use crossinstruct_pipeline::{ImageInput, PlanOptions};

fn label_for(task: &str, role: &str) -> Option<&'static str> {
    Some(match (task, role) {
        ("button-press-topdown-v3", "object") => "the red button",
        ("coffee-push-v3", "object") => "the mug",
        ("plate-slide-v3", "object") => "the plate",
        ("window-close-v3", "object") => "the window handle",
        ("coffee-push-v3", "target") => "the red marker in front of the coffee machine",
        ("plate-slide-v3", "target") => "the goal net",
        (_, "start") => "the gripper",
        _ => return None,
    })
}

#[tokio::test]
async fn builtin_pointer_on_pointing_json() {
    let root = fixtures();
    let mut by_role: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for task in TASKS {
        for seed in SEEDS {
            let mut input = load_job_input(
                &[root.join(task).join("demo/instruction.json")],
                &root.join(task).join(seed).join("scene.json"),
                Mode::Crossinstruct,
                PlanOptions::default(),
            )
            .unwrap();
            // The demo image was taken by view0's camera (corner4), so it can stand in for view0
            // of this scene: pointing on the instruction image itself.
            let images: Vec<(String, Option<ImageInput>)> = if seed == "seed101" {
                vec![
                    (format!("{seed}/view0.png"), None),
                    (
                        "demo/instruction.png".into(),
                        Some(input.instructions[0].image.clone()),
                    ),
                ]
            } else {
                vec![(format!("{seed}/view0.png"), None)]
            };
            for (name0, replace) in images {
                if let Some(img) = replace {
                    input.scene.views[0].image = img;
                }
                let sink = Sink::default();
                let ctx = Context::new(&input, &sink).unwrap();
                let reasoning = BuiltinReasoner.reason(&ctx).await.unwrap();
                let pointed = BuiltinPointer
                    .point(&ctx, &reasoning.keypoints)
                    .await
                    .unwrap();
                for (k, spec) in reasoning.keypoints.iter().enumerate() {
                    let role = spec.metadata["role"].as_str().unwrap();
                    let Some(label) = label_for(task, role) else {
                        continue;
                    };
                    let view_names = [name0.clone(), format!("{seed}/view1.png")];
                    for (v, image) in view_names.iter().enumerate() {
                        if v == 1 && name0.starts_with("demo") {
                            continue; // view1 was scored with the seed's own view0
                        }
                        let (_, truth, radius) = pointing_targets(task, image)
                            .into_iter()
                            .find(|t| t.0 == label)
                            .unwrap();
                        let hit =
                            pointed.pixels[k][v].is_some_and(|p| dist2(p.uv, truth) <= radius);
                        let e = by_role.entry(format!("{role:<6} {label}")).or_default();
                        e.0 += usize::from(hit);
                        e.1 += 1;
                        println!(
                            "{task:<24} {image:<22} {label:<46} {} {:?} truth {truth:?} r {radius}",
                            if hit { "hit " } else { "MISS" },
                            pointed.pixels[k][v].map(|p| p.uv)
                        );
                    }
                }
            }
        }
    }
    let (hits, total) = by_role.values().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    for (k, (h, t)) in &by_role {
        println!("{k:<60} {h}/{t}");
    }
    println!("built-in pointer: {hits}/{total} targets hit");
    // The objects the sketches circle or press are found everywhere; markers, nets and the
    // gripper seen from behind are harder and only reported.
    for (k, (h, t)) in &by_role {
        if k.starts_with("object") {
            assert_eq!(h, t, "{k}: {h}/{t}");
        }
    }
    assert!(hits * 10 >= total * 7, "{hits}/{total}");
}
