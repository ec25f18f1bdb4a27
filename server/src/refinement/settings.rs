//! A refinement request with every default filled in, checked before anything runs, and the
//! experiment ([`Setup`]) it describes. The API and `crossinstruct refine` share both.

use crossinstruct_refine::refine::Setup;
use crossinstruct_refine::sidecar::META_WORLD_TASKS;

use crate::error::AppError;
use crate::model::{RefinementRequest, RefinementSettings};

/// More layouts than this in one run would take hours per evaluation.
const MAX_SEEDS: usize = 200;
const MAX_STEPS: u64 = 2_000_000;
const MAX_SAMPLES: usize = 100;
const MAX_SPREAD: f64 = 10.0;
const HIDDEN: std::ops::RangeInclusive<usize> = 4..=1024;

fn bad(field: &str, detail: String) -> AppError {
    AppError::validation(field, detail)
}

fn seeds(field: &str, given: Option<Vec<u64>>, default: Vec<u64>) -> Result<Vec<u64>, AppError> {
    let seeds = given.unwrap_or(default);
    if seeds.is_empty() || seeds.len() > MAX_SEEDS {
        return Err(bad(
            field,
            format!(
                "`{field}` must list 1 to {MAX_SEEDS} simulator seeds, got {}",
                seeds.len()
            ),
        ));
    }
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(field, format!("`{field}` lists seed {} twice", w[0])));
    }
    Ok(seeds)
}

/// The settings a request asks for. `scene_task` is the task of the job's scene when
/// `crossinstruct sim scene` made it, the default for `task`.
pub fn resolve(
    request: RefinementRequest,
    scene_task: Option<&str>,
) -> Result<RefinementSettings, AppError> {
    let task = match request.task.or_else(|| scene_task.map(str::to_string)) {
        Some(task) => task,
        None => {
            return Err(bad(
                "task",
                "name the Meta-World task with `task` (e.g. \"sweep-into-v3\"): the job's scene was \
                 not made by `crossinstruct sim scene`, so its task is unknown"
                    .into(),
            ));
        }
    };
    if !META_WORLD_TASKS.contains(&task.as_str()) {
        return Err(bad(
            "task",
            format!(
                "{task:?} is not a Meta-World v3 task; one of {}",
                META_WORLD_TASKS.join(", ")
            ),
        ));
    }
    let defaults = Setup::for_task(&task);
    let seeds_ = seeds("seeds", request.seeds, defaults.train_seeds.clone())?;
    let eval_seeds = seeds(
        "eval_seeds",
        request.eval_seeds,
        defaults.eval_seeds.clone(),
    )?;
    if let Some(s) = eval_seeds.iter().find(|s| seeds_.contains(s)) {
        return Err(bad(
            "eval_seeds",
            format!(
                "seed {s} is both a training and a held-back layout; held-back layouts must be new to the policy"
            ),
        ));
    }
    let steps = request.steps.unwrap_or(defaults.online_steps);
    let bc_steps = request.bc_steps.unwrap_or(defaults.bc_steps);
    let offline_steps = request.offline_steps.unwrap_or(defaults.offline_steps);
    for (field, value) in [
        ("steps", steps),
        ("bc_steps", bc_steps),
        ("offline_steps", offline_steps),
    ] {
        if value > MAX_STEPS {
            return Err(bad(
                field,
                format!("`{field}` must be at most {MAX_STEPS}, got {value}"),
            ));
        }
    }
    let eval_every = request.eval_every.unwrap_or(defaults.eval_every);
    if eval_every == 0 {
        return Err(bad(
            "eval_every",
            "`eval_every` must be at least 1 online step".into(),
        ));
    }
    let samples = request.samples.unwrap_or(defaults.samples);
    if samples > MAX_SAMPLES {
        return Err(bad(
            "samples",
            format!("`samples` must be at most {MAX_SAMPLES}, got {samples}"),
        ));
    }
    let spread = request.spread.unwrap_or(defaults.spread);
    if !(spread.is_finite() && spread > 0.0 && spread <= MAX_SPREAD) {
        return Err(bad(
            "spread",
            format!("`spread` must be in (0, {MAX_SPREAD}], got {spread}"),
        ));
    }
    let lambda = request
        .lambda
        .unwrap_or(defaults.config.alpha.unwrap_or(2.5));
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(bad(
            "lambda",
            format!("`lambda` (TD3+BC's α) must be a finite number ≥ 0, got {lambda}"),
        ));
    }
    let hidden = request.hidden.unwrap_or(defaults.config.hidden);
    if !HIDDEN.contains(&hidden) {
        return Err(bad(
            "hidden",
            format!(
                "`hidden` must be between {} and {}, got {hidden}",
                HIDDEN.start(),
                HIDDEN.end()
            ),
        ));
    }
    Ok(RefinementSettings {
        task,
        seeds: seeds_,
        eval_seeds,
        steps,
        samples,
        spread,
        lambda,
        bc_steps,
        offline_steps,
        eval_every,
        hidden,
        seed: request.seed.unwrap_or(defaults.config.seed),
        conditioning: request.conditioning.unwrap_or(defaults.conditioning),
    })
}

/// The experiment the settings describe.
pub fn setup(settings: &RefinementSettings) -> Setup {
    let mut setup = Setup::for_task(&settings.task);
    setup.train_seeds = settings.seeds.clone();
    setup.eval_seeds = settings.eval_seeds.clone();
    setup.online_steps = settings.steps;
    setup.samples = settings.samples;
    setup.spread = settings.spread;
    setup.config.alpha = Some(settings.lambda);
    setup.bc_steps = settings.bc_steps;
    setup.offline_steps = settings.offline_steps;
    setup.eval_every = settings.eval_every;
    setup.config.hidden = settings.hidden;
    setup.config.seed = settings.seed;
    setup.conditioning = settings.conditioning;
    setup
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_refine::refine::Conditioning;

    #[test]
    fn defaults_come_from_the_scene_and_the_experiment() {
        let s = resolve(RefinementRequest::default(), Some("sweep-into-v3")).expect("valid");
        assert_eq!(s.task, "sweep-into-v3");
        assert_eq!(s.seeds, (101..=150).collect::<Vec<_>>());
        assert_eq!(s.eval_seeds, (201..=220).collect::<Vec<_>>());
        assert_eq!(s.lambda, 0.1);
        assert_eq!(s.conditioning, Conditioning::State);
        let setup = setup(&s);
        assert_eq!(setup.online_steps, s.steps);
        assert_eq!(setup.config.alpha, Some(0.1));
    }

    #[test]
    fn bad_requests_name_the_field_to_fix() {
        let field = |r: RefinementRequest, task: Option<&str>| match resolve(r, task) {
            Err(AppError::Validation { field, .. }) => field,
            other => panic!("expected a 422, got {other:?}"),
        };
        assert_eq!(
            field(RefinementRequest::default(), None).as_deref(),
            Some("task")
        );
        let unknown = RefinementRequest {
            task: Some("fly-v3".into()),
            ..RefinementRequest::default()
        };
        assert_eq!(field(unknown, None).as_deref(), Some("task"));
        let overlap = RefinementRequest {
            seeds: Some(vec![1, 2]),
            eval_seeds: Some(vec![2, 3]),
            ..RefinementRequest::default()
        };
        assert_eq!(
            field(overlap, Some("reach-v3")).as_deref(),
            Some("eval_seeds")
        );
        let twice = RefinementRequest {
            seeds: Some(vec![5, 5]),
            ..RefinementRequest::default()
        };
        assert_eq!(field(twice, Some("reach-v3")).as_deref(), Some("seeds"));
        let nan = RefinementRequest {
            lambda: Some(f64::NAN),
            ..RefinementRequest::default()
        };
        assert_eq!(field(nan, Some("reach-v3")).as_deref(), Some("lambda"));
        for spread in [0.0, -1.0, 11.0, f64::INFINITY] {
            let wide = RefinementRequest {
                spread: Some(spread),
                ..RefinementRequest::default()
            };
            assert_eq!(field(wide, Some("reach-v3")).as_deref(), Some("spread"));
        }
        let never = RefinementRequest {
            eval_every: Some(0),
            ..RefinementRequest::default()
        };
        assert_eq!(
            field(never, Some("reach-v3")).as_deref(),
            Some("eval_every")
        );
    }
}
