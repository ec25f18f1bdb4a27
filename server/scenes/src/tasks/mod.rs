//! The demo tasks: the paper's eight simulated tasks and its two real-world ones, each with a
//! seeded scene layout, the ground-truth points a plan is judged against, and a sketched
//! instruction drawn over the demonstration seed's first view the way an operator would.
//!
//! A scene's layout is generated in `layout.rs`; its instruction is sketched in `sketching.rs`.

mod layout;
mod sketching;

use crossinstruct_core::camera::Camera;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::raster::{Frame, Item, encode_png, render};
use crate::world::{self, GRIPPER_HOME, Object, Shape};
pub use layout::{generate, generate_in};
pub use sketching::{Instruction, instruction, instruction_on};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    SlideBlock,
    PushButton,
    CloseDrawer,
    LiftBlock,
    RubbishInBin,
    BasketballInHoop,
    InsertOnPeg,
    Jenga,
    CupsOnPlates,
    Saw,
}

impl Task {
    pub const ALL: [Task; 10] = [
        Task::SlideBlock,
        Task::PushButton,
        Task::CloseDrawer,
        Task::LiftBlock,
        Task::RubbishInBin,
        Task::BasketballInHoop,
        Task::InsertOnPeg,
        Task::Jenga,
        Task::CupsOnPlates,
        Task::Saw,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Task::SlideBlock => "slide-block",
            Task::PushButton => "push-button",
            Task::CloseDrawer => "close-drawer",
            Task::LiftBlock => "lift-block",
            Task::RubbishInBin => "rubbish-in-bin",
            Task::BasketballInHoop => "basketball-in-hoop",
            Task::InsertOnPeg => "insert-on-peg",
            Task::Jenga => "jenga",
            Task::CupsOnPlates => "cups-on-plates",
            Task::Saw => "saw",
        }
    }

    pub fn parse(name: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == name)
    }

    /// What a person is asked to do, in words.
    pub fn description(self) -> &'static str {
        match self {
            Task::SlideBlock => "slide the block onto the target zone",
            Task::PushButton => "press the red button from above",
            Task::CloseDrawer => "push the open drawer shut",
            Task::LiftBlock => "lift the marked block",
            Task::RubbishInBin => "put the rubbish in the bin",
            Task::BasketballInHoop => "drop the ball through the hoop",
            Task::InsertOnPeg => "put the square block with a hole on the peg",
            Task::Jenga => "pull the marked block out of the tower",
            Task::CupsOnPlates => "place each cup on the plate of its colour",
            Task::Saw => "saw three strokes along the marked line",
        }
    }
}

/// A generated scene: objects, cameras and what the task needs to judge a plan.
#[derive(Debug, Clone)]
pub struct Scene {
    pub task: Task,
    pub seed: u64,
    pub objects: Vec<Object>,
    /// The cameras the views are rendered with.
    pub cameras: Vec<Camera>,
    pub look: Look,
}

/// How a scene departs from the nominal rig. The demonstration seed is shot as nominal (its
/// first view is the picture an instruction is drawn on); in the varied setting every other seed turns each camera up
/// to 20° about the table and moves it up to 20 cm, lights the table from another direction and
/// strength, misreports each calibration by 1–2 px, and repaints and resizes its objects, so a
/// planner meets what a new real scene would change.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Unit vector towards the light.
    pub towards_light: Vector3<f64>,
    pub ambient: f32,
    pub diffuse: f32,
    /// What each view's reported calibration gets wrong: its principal point, px (a camera
    /// turned by 0.1–0.2° from where its calibration says).
    pub calibration_error_px: Vec<[f64; 2]>,
}

impl Scene {
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// Named ground-truth points (world frame): the tool centre point at start, and the
    /// task-relevant points of its objects.
    pub fn truth_points(&self) -> Vec<(String, [f64; 3])> {
        let mut out = vec![("gripper".to_string(), GRIPPER_HOME)];
        for o in &self.objects {
            let point = match o.shape {
                Shape::Drawer { .. } => o.drawer_handle().unwrap_or(o.centre()),
                Shape::Patch { .. } => o.base(),
                Shape::Cylinder { .. } if o.name.starts_with("plate") => o.top(),
                Shape::Cylinder { .. } if o.name == "button" => o.top(),
                _ => o.centre(),
            };
            out.push((o.name.clone(), point.coords.into()));
        }
        out
    }

    fn items(&self) -> Vec<Item> {
        let mut items = world::table_items();
        for o in &self.objects {
            items.extend(o.items());
        }
        items.extend(world::gripper_items(Point3::from(GRIPPER_HOME)));
        items
    }

    /// For each rendered item (in drawing order), the index of the object it belongs to.
    pub fn item_owners(&self) -> Vec<Option<usize>> {
        let mut owners = vec![None; world::table_items().len()];
        for (i, o) in self.objects.iter().enumerate() {
            owners.extend(std::iter::repeat_n(Some(i), o.items().len()));
        }
        owners.extend(std::iter::repeat_n(
            None,
            world::gripper_items(Point3::from(GRIPPER_HOME)).len(),
        ));
        owners
    }

    /// Renders every view.
    pub fn render(&self) -> Vec<Frame> {
        let items = self.items();
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let light = world::lighting(
                    self.look.towards_light,
                    self.look.ambient,
                    self.look.diffuse,
                    self.seed * 31 + i as u64,
                );
                render(c, &items, &light)
            })
            .collect()
    }

    /// The calibrations a user of this scene is given: each camera as it is, misreported by
    /// the scene's calibration error.
    pub fn calibrations(&self) -> Vec<crossinstruct_core::camera::CameraCalibration> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let mut calibration =
                    c.to_calibration(crossinstruct_core::camera::Convention::Opencv);
                let error = self
                    .look
                    .calibration_error_px
                    .get(i)
                    .copied()
                    .unwrap_or_default();
                calibration.cx += error[0];
                calibration.cy += error[1];
                calibration
            })
            .collect()
    }

    pub fn render_png(&self) -> Vec<Vec<u8>> {
        self.render().iter().map(encode_png).collect()
    }
}

/// The seed of each task's demonstration scene (the one its instruction is drawn on). Eval seeds
/// are drawn from 1.. and must differ from it.
pub const DEMO_SEED: u64 = 0;

/// Where a scene is shot: in the lab where the demonstration was (the same cameras, nudged by
/// up to 3 cm, the same light), or anywhere (see [`Look`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    Lab,
    Varied,
}
