//! Synchronised multi-camera video (issue 19): one video per camera, decoded with ffmpeg (found
//! on PATH), frames matched across cameras by frame index. Two layouts:
//!
//! - `--videos DIR --cameras CALIB`: every video in DIR (mp4, mov, mkv, avi, webm, m4v) is the
//!   camera of its file stem; CALIB is a COLMAP sparse model whose image names carry the same
//!   stems, or a JSON file `{"cameras": [...]}` whose entries are scene.json camera entries
//!   (name, split, width, height, fx, fy, cx, cy, camera_to_world) plus optional `model` (a
//!   COLMAP camera model name, default PINHOLE) and `params` (its distortion coefficients in
//!   COLMAP order, after the pinhole part) — a scene.json is itself a valid calibration file.
//! - `--n3dv DIR`: the Neural 3D Video layout, `poses_bounds.npy` (LLFF, one row per video in
//!   sorted order) with `camNN.mp4`; cam00 is held out, as in the dataset's protocol.
//!
//! Distorted cameras are resampled to pinhole images (`undistort`), then `--downscale` shrinks
//! them with an area filter.

use super::{colmap, d3dgs::FrameRange, llff, undistort::Pinhole, ImportReport};
use crate::error::{Error, Result};
use crate::scene::{write_scene_json, CameraJson, Layout, MonoKind, SceneJson};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use uf_geom::lens::{Intrinsics, Lens};
use uf_geom::{Camera, Split};

const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mov", "mkv", "avi", "webm", "m4v"];

/// A calibrated camera of a video rig: pose, image size and lens.
#[derive(Clone, Debug)]
pub struct RigCamera {
    pub camera: Camera,
    pub intrinsics: Intrinsics,
}

#[derive(Deserialize)]
struct CalibEntry {
    #[serde(flatten)]
    cam: CameraJson,
    #[serde(default)]
    model: Option<String>,
    #[serde(default)]
    params: Vec<f64>,
}

#[derive(Deserialize)]
struct CalibFile {
    cameras: Vec<CalibEntry>,
}

/// Reads a calibration: a COLMAP sparse directory or a JSON file (module docs).
pub fn read_calibration(path: &Path) -> Result<Vec<RigCamera>> {
    if path.is_dir() {
        let model = colmap::read_model(path)?;
        if model.images.is_empty() {
            return Err(Error::new(path, "the COLMAP model has no images.bin/images.txt: no camera poses"));
        }
        let mut out = Vec::new();
        for im in &model.images {
            let cc = model.cameras.get(&im.camera_id).ok_or_else(|| {
                Error::new(path, format!("image '{}' refers to camera {}, which the model does not have", im.name, im.camera_id))
            })?;
            let intrinsics = cc.intrinsics().map_err(|m| Error::new(path, m))?;
            let name = Path::new(&im.name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let camera = Camera {
                name,
                split: Split::Train,
                width: cc.width,
                height: cc.height,
                fx: intrinsics.fx,
                fy: intrinsics.fy,
                cx: intrinsics.cx,
                cy: intrinsics.cy,
                camera_to_world: im.camera_to_world(),
            };
            out.push(RigCamera { camera, intrinsics });
        }
        return Ok(out);
    }
    let text = crate::limits::read_text(path)?;
    let f: CalibFile = serde_json::from_str(&text).map_err(|e| Error::new(path, format!("not a calibration file: {e}")))?;
    let mut out = Vec::new();
    for e in f.cameras {
        let c = &e.cam;
        let model = e.model.as_deref().unwrap_or("PINHOLE");
        let single_focal = matches!(model, "SIMPLE_PINHOLE" | "SIMPLE_RADIAL" | "RADIAL" | "SIMPLE_RADIAL_FISHEYE" | "RADIAL_FISHEYE");
        if single_focal && c.fx != c.fy {
            return Err(Error::new(path, format!("camera {}: model {model} has one focal length but fx != fy", c.name)));
        }
        let mut p = if single_focal { vec![c.fx, c.cx, c.cy] } else { vec![c.fx, c.fy, c.cx, c.cy] };
        p.extend_from_slice(&e.params);
        let intrinsics = Intrinsics::from_colmap(model, &p).map_err(|m| Error::new(path, format!("camera {}: {m}", c.name)))?;
        crate::limits::image_size(path, c.width, c.height)?;
        let camera = c.to_camera();
        if !camera.pose_is_rigid(1e-4) {
            return Err(Error::new(path, format!("camera {}: camera_to_world is not a rigid transform", c.name)));
        }
        out.push(RigCamera { camera, intrinsics });
    }
    if out.is_empty() {
        return Err(Error::new(path, "the calibration lists no cameras"));
    }
    Ok(out)
}

/// ffmpeg / ffprobe on PATH, or an error naming it.
fn tool(name: &str) -> Result<PathBuf> {
    crate::programs::on_path(name)
        .ok_or_else(|| Error::new(Path::new(name), "not found on PATH (needed to decode video; install ffmpeg, e.g. `apt install ffmpeg`)"))
}

/// Width, height and frame rate of a video's first video stream (ffprobe).
fn probe(video: &Path) -> Result<(usize, usize, f64)> {
    let o = Command::new(tool("ffprobe")?)
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height,avg_frame_rate", "-of", "csv=p=0"])
        .arg(video)
        .output()
        .map_err(|e| Error::new(video, format!("cannot run ffprobe: {e}")))?;
    let s = String::from_utf8_lossy(&o.stdout);
    let parts: Vec<&str> = s.trim().split(',').collect();
    if !o.status.success() || parts.len() < 3 {
        let err = String::from_utf8_lossy(&o.stderr);
        return Err(Error::new(video, format!("not a readable video ({})", err.lines().next().unwrap_or("no video stream"))));
    }
    let (w, h): (usize, usize) = (parts[0].parse().unwrap_or(0), parts[1].parse().unwrap_or(0));
    if w == 0 || h == 0 {
        return Err(Error::new(video, "the video stream has no size"));
    }
    crate::limits::image_size(video, w, h)?;
    let fps = match parts[2].split_once('/') {
        Some((a, b)) => a.parse::<f64>().unwrap_or(0.0) / b.parse::<f64>().unwrap_or(1.0),
        None => parts[2].parse().unwrap_or(0.0),
    };
    Ok((w, h, if fps.is_finite() && fps > 0.0 { fps } else { 30.0 }))
}

/// Decodes the selected frames of `video` into `dir/000000.png`, ... (every decoded frame
/// kept: no frame-rate conversion); returns their paths in order.
fn extract(video: &Path, dir: &Path, frames: FrameRange) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::new(dir, format!("cannot create: {e}")))?;
    let end = frames.end.map_or("1e12".to_string(), |e| e.to_string());
    let select = format!("select='gte(n\\,{})*lt(n\\,{end})*not(mod(n-{}\\,{}))'", frames.start, frames.start, frames.step);
    let o = Command::new(tool("ffmpeg")?)
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(video)
        .args(["-vf", &select, "-fps_mode", "passthrough", "-start_number", "0"])
        .arg(dir.join("%06d.png"))
        .output()
        .map_err(|e| Error::new(video, format!("cannot run ffmpeg: {e}")))?;
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        return Err(Error::new(video, format!("ffmpeg could not decode it ({})", err.lines().next().unwrap_or("?"))));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir).map_err(|e| Error::new(dir, e.to_string()))?.flatten().map(|e| e.path()).collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::new(video, format!("no frames in the selection {}:{}:{}", frames.start, end, frames.step)));
    }
    Ok(files)
}

/// What to take from the videos: the frame range, the output size before downscaling (None:
/// the video's), the integer downscale.
#[derive(Clone, Copy, Debug)]
pub struct Selection {
    pub frames: FrameRange,
    pub size: Option<(usize, usize)>,
    pub downscale: usize,
}

/// One camera's video and calibration.
pub struct VideoCamera {
    pub rig: RigCamera,
    pub video: PathBuf,
}

/// Decodes, undistorts, downscales and writes every camera's frames as a scene at `out`.
pub fn write_video_scene(
    cams: &[VideoCamera],
    out: &Path,
    sel: Selection,
    source: String,
    progress: &dyn Fn(usize, usize),
) -> Result<ImportReport> {
    let Selection { frames, size, downscale } = sel;
    super::check_downscale(out, downscale)?;
    let layout = Layout { root: out.to_path_buf() };
    let tmp = out.join(".frames");
    let mut notes = Vec::new();
    let mut fps = 30.0;
    let mut jsons = Vec::new();
    // One camera at a time: decode, convert, delete the decoded frames (temporary disk stays one
    // camera's). The scene has as many frames as the shortest video; longer ones are cut after.
    let mut counts = Vec::new();
    for (k, c) in cams.iter().enumerate() {
        let (w, h, f) = probe(&c.video)?;
        if k == 0 {
            fps = f / frames.step as f64;
        }
        let files = extract(&c.video, &tmp.join(&c.rig.camera.name), frames)?;
        counts.push(files.len());
        let rig = &c.rig.camera;
        let ph = Pinhole::of(&c.rig.intrinsics, (rig.width, rig.height), (w, h), size);
        if !c.rig.intrinsics.lens.is_identity() {
            notes.push(format!("{}: distortion removed (resampled to pinhole)", rig.name));
        }
        let mut cam = rig.clone();
        (cam.fx, cam.fy, cam.cx, cam.cy) = ph.k;
        (cam.width, cam.height) = ph.size;
        let cam = super::downscaled(&cam, downscale);
        for (f, file) in files.iter().enumerate() {
            let mut img = super::read_flattened(file, super::Background::Black)?;
            if (img.width, img.height) != (w, h) {
                return Err(Error::new(&c.video, format!("frame {f} is {}x{}, the stream says {w}x{h}", img.width, img.height)));
            }
            if let Some(u) = &ph.remap {
                img = u.image(&img);
            }
            super::shrink(img, cam.width, cam.height).write(&layout.image(&cam.name, f))?;
            progress(k * files.len() + f + 1, cams.len() * files.len()); // assumes equal lengths
        }
        let _ = std::fs::remove_dir_all(tmp.join(&c.rig.camera.name));
        jsons.push(CameraJson::from_camera(&cam));
    }
    let n = *counts.iter().min().expect("at least one camera");
    if counts.iter().any(|&c| c != n) {
        notes.push(format!("videos have {counts:?} frames in the selection: the first {n} of each are used"));
        for (c, &k) in jsons.iter().zip(&counts) {
            for f in n..k {
                let p = layout.image(&c.name, f);
                std::fs::remove_file(&p).map_err(|e| Error::new(&p, format!("cannot remove: {e}")))?;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    let mut extra = serde_json::Map::new();
    extra.insert("source".into(), source.into());
    let json = SceneJson { version: 1, frames: n, fps, mono_kind: MonoKind::Disparity, cameras: jsons, extra };
    write_scene_json(out, &json)?;
    Ok(ImportReport { cameras: cams.len(), frames: n, points: 0, notes })
}

/// Video files of a folder, sorted by name.
fn videos_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::new(dir, format!("cannot list videos: {e}")))?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str())))
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(Error::new(dir, format!("no videos ({}) in the folder", VIDEO_EXTENSIONS.join(", "))));
    }
    Ok(v)
}

/// `unifusion import --videos DIR --cameras CALIB`: the videos whose stems the calibration
/// names (a calibrated camera without a video, or a video without calibration, is an error).
pub fn import_videos(dir: &Path, calib: &Path, out: &Path, sel: Selection, progress: &dyn Fn(usize, usize)) -> Result<ImportReport> {
    let rig = read_calibration(calib)?;
    let videos = videos_in(dir)?;
    let mut cams = Vec::new();
    for v in &videos {
        let stem = v.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let r = rig
            .iter()
            .find(|r| r.camera.name == stem)
            .ok_or_else(|| Error::new(calib, format!("has no camera named '{stem}' (for {})", v.display())))?;
        cams.push(VideoCamera { rig: r.clone(), video: v.clone() });
    }
    if let Some(r) = rig.iter().find(|r| !cams.iter().any(|c| c.rig.camera.name == r.camera.name)) {
        return Err(Error::new(dir, format!("has no video for camera '{}' of {}", r.camera.name, calib.display())));
    }
    write_video_scene(&cams, out, sel, format!("videos:{}", dir.display()), progress)
}

/// `unifusion import --n3dv DIR`: Neural 3D Video (poses_bounds.npy + camNN.mp4; cam00 held out).
/// LLFF's (h, w, f) give a pinhole camera with the principal point at the centre.
pub fn import_n3dv(dir: &Path, out: &Path, sel: Selection, progress: &dyn Fn(usize, usize)) -> Result<ImportReport> {
    let pb = dir.join("poses_bounds.npy");
    let poses = llff::read_poses_bounds(&pb)?;
    let videos = videos_in(dir)?;
    if videos.len() != poses.len() {
        return Err(Error::new(&pb, format!("{} poses but {} videos in {}", poses.len(), videos.len(), dir.display())));
    }
    let mut cams = Vec::new();
    for (p, v) in poses.iter().zip(&videos) {
        let name = v.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let [h, w, f] = p.hwf;
        if !(h >= 1.0 && w >= 1.0 && f > 0.0) {
            return Err(Error::new(&pb, format!("{name}: bad (h, w, f) = {:?}", p.hwf)));
        }
        let (w, h) = (w.round() as usize, h.round() as usize);
        crate::limits::image_size(&pb, w, h)?;
        let split = if name == "cam00" { Split::Test } else { Split::Train };
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let camera = Camera { name, split, width: w, height: h, fx: f, fy: f, cx, cy, camera_to_world: p.camera_to_world };
        let intrinsics = Intrinsics { fx: f, fy: f, cx, cy, lens: Lens::Pinhole };
        cams.push(VideoCamera { rig: RigCamera { camera, intrinsics }, video: v.clone() });
    }
    write_video_scene(&cams, out, sel, format!("n3dv:{}", dir.display()), progress)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_calibration_reads_lens_models_and_refuses_bad_entries() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("calib.json");
        let pose = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";
        let cam = |extra: &str| {
            format!(
                r#"{{"name":"c0","split":"train","width":64,"height":48,"fx":50,"fy":50,"cx":32,"cy":24,"camera_to_world":{pose}{extra}}}"#
            )
        };
        std::fs::write(&p, format!(r#"{{"cameras":[{}]}}"#, cam(r#","model":"OPENCV_FISHEYE","params":[0.1,0.01,0,0]"#))).unwrap();
        let r = read_calibration(&p).unwrap();
        assert_eq!(r[0].intrinsics.lens, Lens::Fisheye { k: [0.1, 0.01, 0.0, 0.0] });
        assert_eq!((r[0].camera.width, r[0].intrinsics.cx), (64, 32.0));
        // No model: pinhole.
        std::fs::write(&p, format!(r#"{{"cameras":[{}]}}"#, cam(""))).unwrap();
        assert_eq!(read_calibration(&p).unwrap()[0].intrinsics.lens, Lens::Pinhole);
        // Wrong coefficient count, unknown model, non-rigid pose, no cameras: errors naming the file.
        for bad in [
            format!(r#"{{"cameras":[{}]}}"#, cam(r#","model":"OPENCV","params":[0.1]"#)),
            format!(r#"{{"cameras":[{}]}}"#, cam(r#","model":"NOPE""#)),
            format!(r#"{{"cameras":[{}]}}"#, cam("").replace("[[1,0,0,0]", "[[2,0,0,0]")),
            r#"{"cameras":[]}"#.to_string(),
        ] {
            std::fs::write(&p, &bad).unwrap();
            let e = read_calibration(&p).unwrap_err().to_string();
            assert!(e.contains("calib.json"), "{e}");
        }
    }
}
