//! MASt3R-SfM outputs as the public UniFusion / MAtCha pipeline writes them
//! (`mast3r/run_mast3r*.py` there): one run is a folder with `cameras.json`
//! (`filepaths`, `focals`, `cams2world`: 4x4 camera-to-world, OpenCV axes, in the run's own
//! world) and `pointmaps/<image stem>.json` (`points`: one [x, y, z] per pixel of MASt3R's
//! resized image, `confs`: its H' x W' confidences, >= 1, and `rgb`, unused here). A dynamic
//! capture has one run per frame, `frame_<NNNNN>/mast3r_sfm/`, where NNNNN is the scene's frame
//! index (a scene imported with `--frames a:b` starts at 0); a folder holding one run is
//! static (it stands for every frame).

use crate::error::{Error, Result};
use glam::DMat4;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One image of a run: its file stem, pose and dense point map with confidence.
#[derive(Clone, Debug)]
pub struct View {
    pub stem: String,
    pub cam_to_world: DMat4,
    pub points: Vec<[f32; 3]>,
    pub conf: Vec<f32>,
}

/// One MASt3R-SfM run; `frame` is None for a static run.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub frame: Option<usize>,
    pub views: Vec<View>,
}

#[derive(Deserialize)]
struct CamerasJson {
    filepaths: Vec<String>,
    cams2world: Vec<[[f64; 4]; 4]>,
}

#[derive(Deserialize)]
struct PointmapJson {
    points: Vec<[f32; 3]>,
    confs: Vec<Vec<f32>>,
}

/// Whether `dir` is one MASt3R-SfM run: it holds `cameras.json` (its point maps are then
/// required, and a missing one is named by `read_run`). The one test of what a run is.
fn is_run(dir: &Path) -> bool {
    dir.join("cameras.json").is_file()
}

/// Whether `dir` is MASt3R-SfM output: one run, or `frame_<NNNNN>/` runs.
pub fn is_mast3r(dir: &Path) -> bool {
    is_run(dir) || !frame_runs(dir).unwrap_or_default().is_empty()
}

/// The per-frame runs below `dir`: (frame, run folder) for every `frame_<NNNNN>` that holds
/// one, directly or in `mast3r_sfm/`.
fn frame_runs(dir: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::new(dir, format!("cannot read: {e}")))?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(f) = name.strip_prefix("frame_").and_then(|n| n.parse::<usize>().ok()) else { continue };
        let run = [e.path().join("mast3r_sfm"), e.path()].into_iter().find(|p| is_run(p));
        if let Some(run) = run {
            out.push((f, run));
        }
    }
    out.sort();
    Ok(out)
}

/// Reads the runs in `dir`: itself when it holds `cameras.json`, else its `frame_*` runs (at
/// most `frames`, the scene's frame count: a run past it is an error).
pub fn read(dir: &Path, frames: usize) -> Result<Vec<Run>> {
    if is_run(dir) {
        return Ok(vec![read_run(dir, None)?]);
    }
    let runs = frame_runs(dir)?;
    if runs.is_empty() {
        return Err(Error::new(dir, "holds neither a MASt3R-SfM run (cameras.json, pointmaps/) nor frame_<NNNNN>/ runs"));
    }
    runs.into_iter()
        .map(|(f, p)| {
            if f >= frames {
                return Err(Error::new(&p, format!("frame {f} is past the scene's {frames} frames")));
            }
            read_run(&p, Some(f))
        })
        .collect()
}

/// One run: cameras.json and the point map of every image it lists.
pub fn read_run(dir: &Path, frame: Option<usize>) -> Result<Run> {
    let cp = dir.join("cameras.json");
    let cams: CamerasJson = serde_json::from_str(&crate::limits::read_text(&cp)?).map_err(|e| Error::new(&cp, e.to_string()))?;
    if cams.filepaths.len() != cams.cams2world.len() {
        return Err(Error::new(&cp, format!("{} filepaths but {} cams2world", cams.filepaths.len(), cams.cams2world.len())));
    }
    let mut views = Vec::new();
    for (path, m) in cams.filepaths.iter().zip(&cams.cams2world) {
        // The public code names a point map by the image's base name up to its first dot.
        let base = path.rsplit(['/', '\\']).next().unwrap_or(path);
        let stem = base.split('.').next().unwrap_or(base).to_string();
        let pm = dir.join("pointmaps").join(format!("{stem}.json"));
        let p: PointmapJson = serde_json::from_str(&crate::limits::read_text(&pm)?).map_err(|e| Error::new(&pm, e.to_string()))?;
        let conf: Vec<f32> = p.confs.concat();
        if conf.len() != p.points.len() {
            return Err(Error::new(&pm, format!("{} points but {} confidences", p.points.len(), conf.len())));
        }
        if p.points.iter().flatten().chain(&conf).any(|v| !v.is_finite()) {
            return Err(Error::new(&pm, "points and confidences must be finite"));
        }
        let cam_to_world = DMat4::from_cols_array_2d(m).transpose();
        if !cam_to_world.is_finite() || cam_to_world.row(3) != glam::DVec4::W {
            return Err(Error::new(&cp, format!("cams2world of '{base}' is not a finite rigid 4x4 (last row 0 0 0 1)")));
        }
        views.push(View { stem, cam_to_world, points: p.points, conf });
    }
    Ok(Run { dir: dir.to_path_buf(), frame, views })
}

/// Writes one run in the public layout (for tests and for converting other tools' output).
pub fn write_run(dir: &Path, views: &[View], width: usize) -> Result<()> {
    let pm = dir.join("pointmaps");
    std::fs::create_dir_all(&pm).map_err(|e| Error::new(&pm, e.to_string()))?;
    let cams = serde_json::json!({
        "filepaths": views.iter().map(|v| format!("images/{}.png", v.stem)).collect::<Vec<_>>(),
        "focals": views.iter().map(|_| [1.0]).collect::<Vec<_>>(),
        "cams2world": views.iter().map(|v| v.cam_to_world.transpose().to_cols_array_2d()).collect::<Vec<_>>(),
    });
    crate::atomic::write_json(&dir.join("cameras.json"), &cams)?;
    for v in views {
        let confs: Vec<&[f32]> = v.conf.chunks(width.max(1)).collect();
        let j = serde_json::json!({ "rgb": null, "points": v.points, "confs": confs });
        crate::atomic::write_json(&pm.join(format!("{}.json", v.stem)), &j)?;
    }
    Ok(())
}
