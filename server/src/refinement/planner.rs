//! Plans a simulator layout with the planning pipeline: the layout's calibrated renders are the
//! scene, the instructions are the demonstration. The same code plans for the API's runs and for
//! `crossinstruct refine`.

use std::sync::Arc;

use crossinstruct_core::plan::Mode;
use crossinstruct_core::trajectory::Waypoint;
use crossinstruct_pipeline::files::{Quiet, image_input};
use crossinstruct_pipeline::{
    InstructionInput, JobInput, Pipeline, PlanOptions, SceneInput, ViewInput,
};
use crossinstruct_refine::refine::Planner;
use crossinstruct_refine::sidecar::ResetAnswer;

pub struct PipelinePlanner {
    pub pipeline: Arc<Pipeline>,
    pub instructions: Vec<InstructionInput>,
    pub mode: Mode,
    pub options: PlanOptions,
    /// A multi-threaded runtime's handle: the pipeline's backend calls are driven by its
    /// threads while this (blocking) thread waits.
    pub runtime: tokio::runtime::Handle,
}

impl Planner for PipelinePlanner {
    fn plan(&mut self, _seed: u64, layout: &ResetAnswer) -> Result<Vec<Waypoint>, String> {
        let views = layout
            .views
            .iter()
            .map(|v| {
                Ok(ViewInput {
                    image: image_input(v.png.clone())
                        .ok_or("the simulator's render is not a PNG")?,
                    camera: v.calibration.clone(),
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let input = JobInput {
            instructions: self.instructions.clone(),
            scene: SceneInput {
                views,
                workspace: Some(layout.workspace),
            },
            mode: self.mode,
            options: self.options.clone(),
        };
        let plan = self
            .runtime
            .block_on(self.pipeline.run(&input, &Quiet))
            .map_err(|e| e.to_string())?;
        Ok(plan.waypoints)
    }
}
