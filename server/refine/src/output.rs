//! What a refinement leaves on disk: the dataset as a D4RL-style `.npz` (d3rlpy and CORL read
//! it), the learning curve as CSV and as a PNG plot.

use std::io::Write;
use std::path::Path;

use crossinstruct_core::npy::npy_header;

use crate::refine::{CurvePoint, Report};
use crate::td3bc::Replay;

/// D4RL's arrays: `observations`, `actions`, `rewards`, `next_observations` (float32),
/// `terminals` (success: the episode ended and does not bootstrap) and `timeouts` (the episode
/// ran out of steps), both bool.
pub fn write_dataset(path: &Path, replay: &Replay) -> std::io::Result<()> {
    std::fs::write(path, dataset_npz(replay)?)
}

/// [`write_dataset`]'s file, in memory.
pub fn dataset_npz(replay: &Replay) -> std::io::Result<Vec<u8>> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(true);
    let n = replay.len();
    let mut entry =
        |name: &str, descr: &str, shape: &[usize], data: &[u8]| -> std::io::Result<()> {
            zip.start_file(format!("{name}.npy"), options)
                .map_err(std::io::Error::other)?;
            zip.write_all(&npy_header(descr, shape))?;
            zip.write_all(data)
        };
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    entry(
        "observations",
        "<f4",
        &[n, replay.state_dim],
        &f32s(&replay.states),
    )?;
    entry(
        "actions",
        "<f4",
        &[n, replay.action_dim],
        &f32s(&replay.actions),
    )?;
    entry("rewards", "<f4", &[n], &f32s(&replay.rewards))?;
    entry(
        "next_observations",
        "<f4",
        &[n, replay.state_dim],
        &f32s(&replay.next_states),
    )?;
    let terminals: Vec<u8> = replay
        .not_done
        .iter()
        .map(|d| u8::from(*d == 0.0))
        .collect();
    entry("terminals", "|b1", &[n], &terminals)?;
    let timeouts: Vec<u8> = replay.timeouts.iter().map(|t| u8::from(*t)).collect();
    entry("timeouts", "|b1", &[n], &timeouts)?;
    Ok(zip.finish().map_err(std::io::Error::other)?.into_inner())
}

/// `method,env_steps,updates,success_rate`, one row per evaluation, then the fixed rates
/// (`open_loop`, `bc`) as rows at step 0.
pub fn curve_csv(report: &Report) -> String {
    let mut out = String::from("method,env_steps,updates,success_rate\n");
    out.push_str(&format!("open_loop,0,0,{}\n", report.open_loop));
    out.push_str(&format!("bc,0,0,{}\n", report.bc));
    for p in &report.curve {
        out.push_str(&format!(
            "{},{},{},{}\n",
            p.method, p.env_steps, p.updates, p.success_rate
        ));
    }
    out
}

/// Colours of the plot (the README's legend): TD3+BC blue, TD3 from scratch orange, the
/// open-loop plan grey, BC green; success rate 0–1 up, online steps right.
pub const PLOT_COLOURS: [(&str, [u8; 3]); 4] = [
    ("td3_bc", [31, 119, 180]),
    ("td3", [255, 127, 14]),
    ("open_loop", [128, 128, 128]),
    ("bc", [44, 160, 44]),
];

/// The learning curve as a 640 × 400 PNG (no text: see [`PLOT_COLOURS`]; ticks at every 10 %
/// of success and every fifth of the steps).
pub fn curve_png(report: &Report) -> Vec<u8> {
    let (w, h) = (640u32, 400u32);
    let (left, right, top, bottom) = (40.0, 620.0, 20.0, 370.0);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let max_steps = report.online_steps.max(1) as f64;
    let x_of = |steps: u64| left + (right - left) * steps as f64 / max_steps;
    let y_of = |rate: f64| bottom - (bottom - top) * rate.clamp(0.0, 1.0);
    let grid = [235, 235, 235];
    for i in 0..=10 {
        line(
            &mut img,
            (left, y_of(i as f64 / 10.0)),
            (right, y_of(i as f64 / 10.0)),
            grid,
            false,
        );
    }
    for i in 0..=5 {
        let x = left + (right - left) * i as f64 / 5.0;
        line(&mut img, (x, top), (x, bottom), grid, false);
    }
    line(&mut img, (left, bottom), (right, bottom), [0, 0, 0], false);
    line(&mut img, (left, top), (left, bottom), [0, 0, 0], false);
    let colour = |name: &str| {
        PLOT_COLOURS
            .iter()
            .find(|(n, _)| *n == name)
            .map_or([0, 0, 0], |(_, c)| *c)
    };
    for (name, rate) in [("open_loop", report.open_loop), ("bc", report.bc)] {
        line(
            &mut img,
            (left, y_of(rate)),
            (right, y_of(rate)),
            colour(name),
            true,
        );
    }
    for method in ["td3", "td3_bc"] {
        let points: Vec<&CurvePoint> = report.curve.iter().filter(|p| p.method == method).collect();
        for pair in points.windows(2) {
            let a = (x_of(pair[0].env_steps), y_of(pair[0].success_rate));
            let b = (x_of(pair[1].env_steps), y_of(pair[1].success_rate));
            for d in [-1.0, 0.0, 1.0] {
                line(
                    &mut img,
                    (a.0, a.1 + d),
                    (b.0, b.1 + d),
                    colour(method),
                    false,
                );
            }
        }
        for p in points {
            let (x, y) = (x_of(p.env_steps), y_of(p.success_rate));
            for dx in -3..=3 {
                for dy in -3..=3 {
                    put(
                        &mut img,
                        x + f64::from(dx),
                        y + f64::from(dy),
                        colour(method),
                    );
                }
            }
        }
    }
    let mut png = Vec::new();
    // Encoding an in-memory RGB image into a Vec cannot fail.
    let _ = image::DynamicImage::ImageRgb8(img)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png);
    png
}

fn put(img: &mut image::RgbImage, x: f64, y: f64, colour: [u8; 3]) {
    let (x, y) = (x.round(), y.round());
    if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(colour));
    }
}

fn line(img: &mut image::RgbImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3], dashed: bool) {
    let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    for i in 0..=n {
        if dashed && (i / 6) % 2 == 1 {
            continue;
        }
        let f = i as f64 / n as f64;
        put(img, a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f, colour);
    }
}
