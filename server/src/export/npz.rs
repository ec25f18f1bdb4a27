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

pub use crossinstruct_core::npy::npy_header;

const OBS: usize = 8;
const ACT: usize = 7;

/// Bytes of array data per row: observations and next observations (f32 × 8 each), actions
/// (f32 × 7), reward (f32), terminal and timeout (bool), episode id (i64).
const BYTES_PER_ROW: u64 = (2 * OBS as u64 + ACT as u64 + 1) * 4 + 2 + 8;

/// The size of the archive for `samples` episodes of `steps` rows, within a few kilobytes (zip
/// and npy headers): known before anything is sampled, so a limit can refuse it up front.
pub fn estimated_bytes(samples: usize, steps: usize) -> u64 {
    let rows = samples as u64 * steps as u64;
    rows * BYTES_PER_ROW + samples as u64 * 8 + 8 * 256
}

/// Writes the dataset of `options.samples` trajectories drawn from the plan's distribution as
/// an `.npz` to `out`, one array after another and row by row, so that only the sampled
/// positions are held in memory (24 bytes a row), never the file. Returns `out`.
pub fn write_dataset<W: Write>(out: W, plan: &Plan, options: &ExportOptions) -> std::io::Result<W> {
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
    let observation = |p: &[f64; 3], t: usize| {
        let w = &plan.waypoints[t];
        let q = crossinstruct_core::trajectory::normalize_quaternion(w.orientation);
        [p[0], p[1], p[2], q[0], q[1], q[2], q[3], w.gripper].map(|v| v as f32)
    };
    let next = |t: usize| if t + 1 == h { t } else { t + 1 };
    let rotations: Vec<_> = (0..h)
        .map(|t| {
            rotation_between(
                plan.waypoints[t].orientation,
                plan.waypoints[next(t)].orientation,
            )
        })
        .collect();

    let mut zip = zip::ZipWriter::new_stream(out);
    let options_zip = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(estimated_bytes(samples.len(), h) >= u64::from(u32::MAX));
    let entry = |zip: &mut zip::ZipWriter<zip::write::StreamWriter<W>>,
                 name: &str,
                 descr: &str,
                 shape: &[usize]|
     -> std::io::Result<()> {
        zip.start_file(format!("{name}.npy"), options_zip)
            .map_err(std::io::Error::other)?;
        zip.write_all(&npy_header(descr, shape))
    };
    let mut row = Vec::with_capacity(64);
    let mut each_row = |zip: &mut zip::ZipWriter<zip::write::StreamWriter<W>>,
                        fill: &dyn Fn(&mut Vec<u8>, usize, usize)|
     -> std::io::Result<()> {
        for e in 0..samples.len() {
            for t in 0..h {
                row.clear();
                fill(&mut row, e, t);
                zip.write_all(&row)?;
            }
        }
        Ok(())
    };
    let f32s = |row: &mut Vec<u8>, values: &[f32]| {
        for v in values {
            row.extend_from_slice(&v.to_le_bytes());
        }
    };

    entry(&mut zip, "observations", "<f4", &[rows, OBS])?;
    each_row(&mut zip, &|row, e, t| {
        f32s(row, &observation(&samples[e][t], t))
    })?;
    entry(&mut zip, "actions", "<f4", &[rows, ACT])?;
    each_row(&mut zip, &|row, e, t| {
        let (p, q) = (&samples[e][t], &samples[e][next(t)]);
        let rotation = &rotations[t];
        f32s(
            row,
            &[
                q[0] - p[0],
                q[1] - p[1],
                q[2] - p[2],
                rotation.x,
                rotation.y,
                rotation.z,
                plan.waypoints[next(t)].gripper,
            ]
            .map(|v| v as f32),
        )
    })?;
    entry(&mut zip, "next_observations", "<f4", &[rows, OBS])?;
    each_row(&mut zip, &|row, e, t| {
        f32s(row, &observation(&samples[e][next(t)], next(t)))
    })?;
    entry(&mut zip, "rewards", "<f4", &[rows])?;
    each_row(&mut zip, &|row, _, t| {
        f32s(row, &[if t + 1 == h { 1.0 } else { 0.0 }])
    })?;
    entry(&mut zip, "terminals", "|b1", &[rows])?;
    each_row(&mut zip, &|row, _, t| row.push(u8::from(t + 1 == h)))?;
    entry(&mut zip, "timeouts", "|b1", &[rows])?;
    each_row(&mut zip, &|row, _, _| row.push(0))?;
    entry(&mut zip, "episode_ids", "<i8", &[rows])?;
    each_row(&mut zip, &|row, e, _| {
        row.extend_from_slice(&(e as i64).to_le_bytes())
    })?;
    entry(&mut zip, "episode_starts", "<i8", &[samples.len()])?;
    for e in 0..samples.len() {
        zip.write_all(&((e * h) as i64).to_le_bytes())?;
    }
    Ok(zip.finish().map_err(std::io::Error::other)?.into_inner())
}

/// The whole dataset in memory (the command line's export, which writes a file).
pub fn dataset(plan: &Plan, options: &ExportOptions) -> std::io::Result<Vec<u8>> {
    write_dataset(Vec::new(), plan, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_shaped() {
        let bytes = npy_header("<f4", &[2, 3]);
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap_or("");
        assert!(header.contains("'shape': (2, 3)"), "{header}");
        assert!(header.ends_with('\n'));
        assert_eq!(bytes.len(), 10 + header_len);
    }
}
