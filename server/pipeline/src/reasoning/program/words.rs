//! What a sketch's labels say about its paths: each label belongs to the path nearest to it;
//! its grasp and release words happen at the stop of that path nearest the label, its move and
//! press words say what the path does, and its colour words name the keypoint nearest it. A
//! path with no label of its own does what the nearest labelled path does.

use super::{Action, LabelReading, PathPlan, ReadWordNote, Stop, StopKind};
use crate::backend::KeypointSpec;
use crate::reasoning::sketch::{Geometry, Path, dist};
use crate::reasoning::vocabulary::{Meaning, ReadWord, read_label};
use crossinstruct_core::domain::TextLabel;

/// Reads every label onto its path (and the keypoints its colour words name), then gives the
/// unlabelled paths the words of the nearest labelled one. Returns how each label was read.
pub(super) fn read(
    geometry: &Geometry,
    texts: &[TextLabel],
    paths: &mut [PathPlan],
    keypoints: &mut [KeypointSpec],
) -> Vec<LabelReading> {
    // Words: each label to its nearest path.
    let mut labels = Vec::with_capacity(texts.len());
    let mut labelled = vec![false; paths.len()];
    for text in texts {
        let words = read_label(&text.text);
        let path = geometry
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| (i, p.distance_to(text.at)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        if let Some(i) = path {
            labelled[i] = true;
            let circled: Vec<usize> = paths[i]
                .stops
                .iter()
                .filter(|s| {
                    s.anchor.is_some_and(|k| {
                        keypoints[k]
                            .hints
                            .exemplar
                            .as_ref()
                            .is_some_and(|e| e.outline.is_some())
                    })
                })
                .map(|s| s.at)
                .collect();
            apply_words(&mut paths[i], &geometry.paths[i], &words, text.at, &circled);
            // Colour words name the keypoint nearest the label.
            for w in &words {
                if let Meaning::Colour(c) = &w.meaning
                    && let Some(k) = nearest_keypoint(keypoints, text.at)
                {
                    keypoints[k].hints.colour = Some(c.clone());
                    keypoints[k].label = format!("the {c} thing ({})", keypoints[k].label);
                }
            }
        }
        labels.push(LabelReading {
            text: text.text.clone(),
            path,
            words: words
                .iter()
                .map(|w| ReadWordNote {
                    word: w.word.clone(),
                    meaning: w.meaning.clone(),
                    read_as: format!("{} → {}", w.word, w.meaning.describe()),
                })
                .collect(),
        });
    }
    // Unlabelled paths do what the nearest labelled path does.
    for i in 0..paths.len() {
        if labelled[i] {
            continue;
        }
        let donor = (0..paths.len()).filter(|&j| labelled[j]).min_by(|&a, &b| {
            let d = |j: usize| dist(geometry.paths[j].tail(), geometry.paths[i].tail());
            d(a).total_cmp(&d(b))
        });
        if let Some(j) = donor {
            let (action, repeat, until_stopped) =
                (paths[j].action, paths[j].repeat, paths[j].until_stopped);
            let by_kind = |s: Option<usize>| s.map(|s| paths[j].stops[s].kind);
            let (grasp, release) = (by_kind(paths[j].grasp_at), by_kind(paths[j].release_at));
            let p = &mut paths[i];
            p.action = action;
            p.repeat = repeat;
            p.until_stopped = until_stopped;
            let find = |kind: Option<StopKind>, p: &PathPlan| {
                kind.and_then(|k| p.stops.iter().position(|s| s.kind == k))
            };
            p.grasp_at = find(grasp, p);
            p.release_at = find(release, p);
        }
    }
    labels
}

fn apply_words(
    plan: &mut PathPlan,
    path: &Path,
    words: &[ReadWord],
    at: [f64; 2],
    circled: &[usize],
) {
    let nearest_stop = |among: &dyn Fn(&Stop) -> bool| {
        plan.stops
            .iter()
            .enumerate()
            .filter(|(_, s)| among(s))
            .min_by(|a, b| dist(path.points[a.1.at], at).total_cmp(&dist(path.points[b.1.at], at)))
            .map(|(i, _)| i)
    };
    let has = |m: &Meaning| words.iter().any(|w| &w.meaning == m);
    let (grasp, release) = (has(&Meaning::Grasp), has(&Meaning::Release));
    if grasp && release {
        plan.grasp_at = Some(0);
        plan.release_at = Some(plan.stops.len() - 1);
    } else if grasp {
        // What is grasped is a thing: a circled one when the path has one ("lift" written
        // halfway up the arrow still lifts what the arrow starts on).
        let on_circle = |s: &Stop| circled.contains(&s.at);
        plan.grasp_at = nearest_stop(&on_circle).or_else(|| nearest_stop(&|_| true));
    } else if release {
        plan.release_at = nearest_stop(&|_| true);
    }
    if has(&Meaning::Press) {
        plan.action = Action::Press;
    } else if (has(&Meaning::Move) || has(&Meaning::Shut)) && plan.action != Action::Press {
        plan.action = Action::Move;
        plan.until_stopped |= has(&Meaning::Shut);
    }
    for w in words {
        if let Meaning::Repeat(n) = w.meaning {
            plan.repeat = n;
        }
    }
}

fn nearest_keypoint(keypoints: &[KeypointSpec], p: [f64; 2]) -> Option<usize> {
    keypoints
        .iter()
        .enumerate()
        .filter_map(|(i, k)| Some((i, dist(k.hints.instruction_uv?, p))))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::super::testing::{circle, label, program, stroke};
    use super::*;
    use crate::backend::Role;
    use crossinstruct_core::domain::StrokeKind;

    #[test]
    fn an_unknown_word_leaves_the_arrow_to_be_followed() {
        let (p, k) = program(
            vec![stroke(StrokeKind::Arrow, vec![[10.0, 10.0], [100.0, 40.0]])],
            vec![label("reach", [105.0, 30.0]), label("wiggle", [60.0, 20.0])],
        );
        assert_eq!(p.paths[0].action, Action::Follow);
        assert_eq!(p.paths[0].grasp_at, None);
        assert_eq!(k.len(), 2);
        let notes: Vec<&str> = p
            .labels
            .iter()
            .flat_map(|l| l.words.iter().map(|w| w.read_as.as_str()))
            .collect();
        assert_eq!(
            notes,
            [
                "reach → follow the arrow",
                "wiggle → not in the vocabulary: follow the arrow as drawn"
            ]
        );
    }

    #[test]
    fn pick_and_place_on_separate_strokes_grasp_at_the_joint_and_release_at_the_head() {
        // Gripper → onto the block; block → up → the shelf (one chained path).
        let (p, k) = program(
            vec![
                stroke(
                    StrokeKind::Arrow,
                    vec![[10.0, 10.0], [60.0, 20.0], [100.0, 100.0]],
                ),
                stroke(
                    StrokeKind::Arrow,
                    vec![[102.0, 98.0], [150.0, 40.0], [200.0, 50.0]],
                ),
            ],
            vec![label("pick", [80.0, 110.0]), label("place", [210.0, 45.0])],
        );
        assert_eq!(p.paths.len(), 1);
        let path = &p.paths[0];
        let grasp = &path.stops[path.grasp_at.unwrap()];
        assert_eq!(grasp.kind, StopKind::Joint);
        assert_eq!(path.stops[path.release_at.unwrap()].kind, StopKind::Head);
        assert_eq!(k[path.tail().anchor.unwrap()].hints.role, Role::Start);
    }

    #[test]
    fn colour_words_name_the_nearest_keypoint() {
        let (_, k) = program(
            vec![
                circle([50.0, 50.0], 12.0),
                stroke(StrokeKind::Arrow, vec![[50.0, 50.0], [150.0, 50.0]]),
            ],
            vec![label("slide red", [45.0, 75.0])],
        );
        assert_eq!(k[0].hints.colour.as_deref(), Some("red"));
    }
}
