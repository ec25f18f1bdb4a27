//! The reasoning stage (DESIGN §2): the instructions read, the keypoints of the task named.
//! Backends: an OpenAI-compatible reasoning model ([`crate::openai`]) or the built-in reasoner
//! here, which reads the sketch itself — its geometry ([`sketch`]), its words
//! ([`vocabulary`]) — into a [`Program`]: the keypoints every path is anchored to and what
//! happens along each path ([`program`]). The built-in reasoner's later stages (drawing,
//! orienting) carry that program out.

pub mod program;
pub mod sketch;
pub mod vocabulary;

use std::time::Instant;

use crossinstruct_core::plan::Stage;
use futures::future::BoxFuture;
use serde_json::json;

use crate::PipelineError;
use crate::backend::{
    Context, DrawInput, DrawingOut, OrientInput, OrientingOut, Reasoner, ReasoningOut,
};
pub use program::{Action, PathPlan, Program, Stop, StopKind};
pub use sketch::SketchError;

pub const REASONER_NAME: &str = "builtin-reasoner";

/// The exemplar radius of an anchor no circle gives a size to: 3 % of the image's long side.
fn default_radius(ctx: &Context<'_>, instruction: usize) -> f64 {
    let img = &ctx.instructions[instruction];
    0.03 * img.width.max(img.height) as f64
}

/// Reads the first instruction whose sketch can be read; the errors of all when none can.
pub fn reason_builtin(ctx: &Context<'_>) -> Result<ReasoningOut, PipelineError> {
    let mut errors = Vec::new();
    for (index, instruction) in ctx.input.instructions.iter().enumerate() {
        let built = sketch::read(&instruction.sketch).and_then(|g| {
            program::build(
                index,
                &g,
                &instruction.sketch.texts,
                default_radius(ctx, index),
            )
        });
        match built {
            Ok((program, keypoints)) => {
                return Ok(ReasoningOut {
                    keypoints,
                    notes: json!({"labels": program.labels}),
                    program: Some(program),
                });
            }
            Err(e) => errors.push(format!(
                "instruction {index} ({:?}): {e}",
                instruction.title
            )),
        }
    }
    Err(PipelineError::Permanent(format!(
        "the built-in reasoner could not read the instruction: {}",
        errors.join("; ")
    )))
}

/// The built-in reasoner: reads the sketch, carries it into the scene, orients the hand.
#[derive(Default)]
pub struct BuiltinReasoner;

impl Reasoner for BuiltinReasoner {
    fn name(&self) -> String {
        REASONER_NAME.into()
    }

    fn reason<'a>(
        &'a self,
        ctx: &'a Context<'_>,
    ) -> BoxFuture<'a, Result<ReasoningOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let out = reason_builtin(ctx)?;
            ctx.record_builtin(
                Stage::Reasoning,
                REASONER_NAME,
                json!({"instructions": ctx.input.instructions.iter().map(|i| json!({"title": i.title, "image_sha256": i.image.sha256, "sketch": i.sketch})).collect::<Vec<_>>()}),
                json!({"keypoints": out.keypoints, "program": out.program}),
                started,
            );
            Ok(out)
        })
    }

    fn draw<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: DrawInput<'a>,
    ) -> BoxFuture<'a, Result<DrawingOut, PipelineError>> {
        Box::pin(async move { crate::drawing::run_builtin(ctx, &input, REASONER_NAME) })
    }

    fn orient<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: OrientInput<'a>,
    ) -> BoxFuture<'a, Result<OrientingOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let (out, q) = crate::orienting::builtin(&input);
            ctx.record_builtin(
                Stage::Orienting,
                REASONER_NAME,
                json!({"steps": input.means.len(), "push_direction": input.drawing.motion.as_ref().and_then(|m| m.push_direction)}),
                json!({"orientation": q, "gripper_changes": out.gripper.windows(2).enumerate().filter(|(_, w)| w[0] != w[1]).map(|(t, w)| json!({"t": t + 1, "gripper": w[1]})).collect::<Vec<_>>()}),
                started,
            );
            Ok(out)
        })
    }
}
