//! The camera an instruction image is read through. When the instruction is registered to a
//! view ([`crate::registration`]) it is that view's calibrated camera, exactly. Otherwise the
//! view whose picture looks most like the instruction image stands in for it: an instruction
//! pixel is carried to that view around the anchor matched best there, scaled by the size ratio the
//! match measured (upright cameras keep the image's up as the world's up, so no rotation), and
//! read through that view's calibration. The stand-in is only as good as the two viewpoints
//! are alike; the 3D transfer ([`super::transfer`]) needs no more than directions and scale
//! near the anchors from it.

use crossinstruct_core::camera::{Camera, Ray};
use nalgebra::Point2;

use crate::backend::Context;

/// How instruction pixels become rays in the world.
#[derive(Debug, Clone)]
pub struct InstructionCamera<'c> {
    pub camera: &'c Camera,
    /// Which view's calibration it uses.
    pub view: usize,
    /// Whether that view took the instruction image (else it stands in for an unknown camera).
    pub registered: bool,
    /// Instruction pixel `p` is view pixel `to + scale · (p − from)`.
    from: [f64; 2],
    to: [f64; 2],
    scale: f64,
}

/// An anchor as matched in the views: its instruction pixel, and per view its pixel, the
/// match's confidence and scale.
pub struct MatchedAnchor {
    pub instruction_uv: [f64; 2],
    pub per_view: Vec<Option<([f64; 2], f64, f64)>>,
}

impl<'c> InstructionCamera<'c> {
    /// The instruction's camera: registered, else the stand-in from the best-matched anchor.
    /// `None` when the instruction is not registered and no anchor was matched.
    pub fn new(
        ctx: &'c Context<'_>,
        instruction: usize,
        anchors: &[MatchedAnchor],
    ) -> Option<Self> {
        if let Some(r) = ctx.registration().get(instruction) {
            let mut c = InstructionCamera::registered(&ctx.cameras[r.view], r.view);
            c.to = [r.shift[0] as f64, r.shift[1] as f64];
            return Some(c);
        }
        // The view most like the instruction image stands in for its camera, placed by the
        // anchor matched best in it.
        let view = ctx.registration().most_alike(instruction);
        let (a, v, (uv, _, scale)) = anchors
            .iter()
            .flat_map(|a| {
                a.per_view
                    .iter()
                    .enumerate()
                    .filter_map(move |(v, m)| Some((a, v, (*m)?)))
            })
            .filter(|(_, v, _)| view.is_none_or(|w| w == *v))
            .max_by(|x, y| x.2.1.total_cmp(&y.2.1))?;
        Some(InstructionCamera {
            camera: &ctx.cameras[v],
            view: v,
            registered: false,
            from: a.instruction_uv,
            to: uv,
            scale: scale.clamp(0.2, 5.0),
        })
    }

    /// The camera of view `view`, which took the instruction image.
    pub fn registered(camera: &'c Camera, view: usize) -> Self {
        InstructionCamera {
            camera,
            view,
            registered: true,
            from: [0.0, 0.0],
            to: [0.0, 0.0],
            scale: 1.0,
        }
    }

    /// The view pixel an instruction pixel stands for.
    pub fn to_view(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.to[0] + self.scale * (p[0] - self.from[0]),
            self.to[1] + self.scale * (p[1] - self.from[1]),
        ]
    }

    /// The ray through an instruction pixel.
    pub fn ray(&self, p: [f64; 2]) -> Option<Ray> {
        let q = self.to_view(p);
        self.camera.unproject(Point2::new(q[0], q[1]))
    }
}
