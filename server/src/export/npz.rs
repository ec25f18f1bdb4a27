//! Trajectories sampled from p(τ) as a D4RL-style offline-RL dataset in a NumPy `.npz`: an
//! uncompressed zip of `.npy` arrays (format 1.0), which `np.load` reads without pickling.
//!
//! Each sampled trajectory is one episode of H rows; row t holds the observation at step t, the
//! action that leads to step t+1, and whether the episode ends there:
//! - `observations`, `next_observations` (float32, rows × 8): position (m), quaternion
//!   `[qx, qy, qz, qw]`, gripper (0 open, 1 closed);
//! - `actions` (float32, rows × 7): position delta (m), rotation delta as a world-frame
//!   axis-angle vector (rad), the next gripper state; the last row of an episode is a zero motion;
//! - `rewards` (float32): 1 on the last row of each episode (the plan's goal), else 0;
//! - `terminals` (bool): true on each episode's last row; `timeouts` (bool): all false;
//! - `episode_ids` (int64, rows) and `episode_starts` (int64, episodes): the per-episode index.

use std::io::Write;

use crossinstruct_core::plan::Plan;
use crossinstruct_core::trajectory::{SampleNoise, TrajectoryDistribution};

use super::{ExportOptions, rotation_between};

/// One array: little-endian element bytes, their NumPy dtype, and the shape.
pub struct NpyArray {
    pub name: &'static str,
    pub descr: &'static str,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl NpyArray {
    fn f32(name: &'static str, shape: Vec<usize>, values: &[f32]) -> Self {
        NpyArray {
            name,
            descr: "<f4",
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    fn i64(name: &'static str, values: &[i64]) -> Self {
        NpyArray {
            name,
            descr: "<i8",
            shape: vec![values.len()],
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    fn bool(name: &'static str, values: &[bool]) -> Self {
        NpyArray {
            name,
            descr: "|b1",
            shape: vec![values.len()],
            data: values.iter().map(|&v| v as u8).collect(),
        }
    }

    /// The `.npy` file: magic, version 1.0, a header dict padded so the data starts on a
    /// 64-byte boundary, then the data in C order.
    pub fn to_npy(&self) -> Vec<u8> {
        let shape = match self.shape.as_slice() {
            [n] => format!("({n},)"),
            dims => format!(
                "({})",
                dims.iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}",
            self.descr
        );
        let unpadded = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.data.len());
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(&self.data);
        out
    }
}

/// Zips `arrays` as `<name>.npy` entries, stored (as `np.savez` does).
pub fn write_npz(arrays: &[NpyArray]) -> std::io::Result<Vec<u8>> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(false);
    for a in arrays {
        zip.start_file(format!("{}.npy", a.name), options)
            .map_err(std::io::Error::other)?;
        zip.write_all(&a.to_npy())?;
    }
    Ok(zip.finish().map_err(std::io::Error::other)?.into_inner())
}

const OBS: usize = 8;
const ACT: usize = 7;

/// The dataset of `options.samples` trajectories drawn from the plan's distribution.
pub fn dataset(plan: &Plan, options: &ExportOptions) -> std::io::Result<Vec<u8>> {
    let distribution = TrajectoryDistribution {
        waypoints: plan.waypoints.clone(),
    };
    let noise = if options.correlated {
        SampleNoise::Correlated {
            length_scale: options.length_scale,
        }
    } else {
        SampleNoise::Independent
    };
    let samples = distribution.sample(options.samples, noise, options.seed);
    let h = plan.waypoints.len();
    let rows = samples.len() * h;
    let mut observations = Vec::with_capacity(rows * OBS);
    let mut next_observations = Vec::with_capacity(rows * OBS);
    let mut actions = Vec::with_capacity(rows * ACT);
    let mut rewards = Vec::with_capacity(rows);
    let mut terminals = Vec::with_capacity(rows);
    let mut episode_ids = Vec::with_capacity(rows);
    let mut episode_starts = Vec::with_capacity(samples.len());
    let obs = |p: &[f64; 3], t: usize| {
        let w = &plan.waypoints[t];
        let q = crossinstruct_core::trajectory::normalize_quaternion(w.orientation);
        [p[0], p[1], p[2], q[0], q[1], q[2], q[3], w.gripper].map(|v| v as f32)
    };
    for (e, positions) in samples.iter().enumerate() {
        episode_starts.push((e * h) as i64);
        for t in 0..h {
            let last = t + 1 == h;
            let next = if last { t } else { t + 1 };
            observations.extend_from_slice(&obs(&positions[t], t));
            next_observations.extend_from_slice(&obs(&positions[next], next));
            let (a, b) = (&plan.waypoints[t], &plan.waypoints[next]);
            let rotation = rotation_between(a.orientation, b.orientation);
            actions.extend_from_slice(
                &[
                    positions[next][0] - positions[t][0],
                    positions[next][1] - positions[t][1],
                    positions[next][2] - positions[t][2],
                    rotation.x,
                    rotation.y,
                    rotation.z,
                    b.gripper,
                ]
                .map(|v| v as f32),
            );
            rewards.push(if last { 1.0f32 } else { 0.0 });
            terminals.push(last);
            episode_ids.push(e as i64);
        }
    }
    let arrays = [
        NpyArray::f32("observations", vec![rows, OBS], &observations),
        NpyArray::f32("actions", vec![rows, ACT], &actions),
        NpyArray::f32("next_observations", vec![rows, OBS], &next_observations),
        NpyArray::f32("rewards", vec![rows], &rewards),
        NpyArray::bool("terminals", &terminals),
        NpyArray::bool("timeouts", &vec![false; rows]),
        NpyArray::i64("episode_ids", &episode_ids),
        NpyArray::i64("episode_starts", &episode_starts),
    ];
    write_npz(&arrays)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_shaped() {
        let a = NpyArray::f32("x", vec![2, 3], &[0.0; 6]);
        let bytes = a.to_npy();
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap_or("");
        assert!(header.contains("'shape': (2, 3)"), "{header}");
        assert!(header.ends_with('\n'));
        assert_eq!(bytes.len(), 10 + header_len + 24);
    }
}
