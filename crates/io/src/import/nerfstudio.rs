//! nerfstudio / Blender `transforms.json` (OpenGL camera axes: x right, y up, z back).
//!
//! Intrinsics come from `fl_x, fl_y, cx, cy, w, h` (top level or per frame) or from
//! `camera_angle_x` and the image size (Blender). Sibling `transforms_test.json` /
//! `transforms_val.json` next to a `transforms_train.json` become the test split. Frames with a
//! `time` key are grouped into synchronised cameras by identical pose.

use super::ImportedView;
use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use uf_geom::{Camera, DMat4, Split};

#[derive(Deserialize, Default, Clone)]
struct Intr {
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<usize>,
    h: Option<usize>,
    camera_angle_x: Option<f64>,
}

#[derive(Deserialize)]
struct Frame {
    file_path: String,
    transform_matrix: [[f64; 4]; 4],
    time: Option<f64>,
    #[serde(flatten)]
    intr: Intr,
}

#[derive(Deserialize)]
struct Transforms {
    #[serde(flatten)]
    intr: Intr,
    frames: Option<Vec<Frame>>,
}

/// OpenGL camera-to-world to OpenCV: flip the camera y and z axes.
pub fn opengl_to_opencv(m: DMat4) -> DMat4 {
    m * DMat4::from_diagonal(glam::DVec4::new(1.0, -1.0, -1.0, 1.0))
}

fn resolve_image(base: &Path, file_path: &str) -> Option<PathBuf> {
    let p = base.join(file_path);
    if p.is_file() {
        return Some(p);
    }
    ["png", "jpg", "jpeg", "PNG", "JPG"].iter().map(|e| base.join(format!("{file_path}.{e}"))).find(|p| p.is_file())
}

fn parse_file(path: &Path, split: Split) -> Result<Vec<(Camera, PathBuf, Option<f64>)>> {
    let text = crate::limits::read_text(path)?;
    let t: Transforms = serde_json::from_str(&text).map_err(|e| Error::new(path, format!("invalid transforms.json: {e}")))?;
    let frames = t.frames.ok_or_else(|| Error::new(path, "transforms.json has no \"frames\" list"))?;
    if frames.is_empty() {
        return Err(Error::new(path, "transforms.json has an empty \"frames\" list"));
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let img =
            resolve_image(base, &f.file_path).ok_or_else(|| Error::new(path, format!("frame {i}: image '{}' not found", f.file_path)))?;
        let (iw, ih) = image::image_dimensions(&img).map_err(|e| Error::new(&img, format!("cannot read image: {e}")))?;
        let pick = |a: Option<f64>, b: Option<f64>| a.or(b);
        let w = f.intr.w.or(t.intr.w).unwrap_or(iw as usize);
        let h = f.intr.h.or(t.intr.h).unwrap_or(ih as usize);
        let fx = match (pick(f.intr.fl_x, t.intr.fl_x), pick(f.intr.camera_angle_x, t.intr.camera_angle_x)) {
            (Some(fx), _) => fx,
            (None, Some(a)) => 0.5 * w as f64 / (0.5 * a).tan(),
            (None, None) => return Err(Error::new(path, format!("frame {i}: no focal length (fl_x or camera_angle_x)"))),
        };
        let fy = pick(f.intr.fl_y, t.intr.fl_y).unwrap_or(fx);
        let name = Path::new(&f.file_path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or(format!("view{i}"));
        let m = DMat4::from_cols_array_2d(&f.transform_matrix).transpose();
        let cam = Camera {
            name,
            split,
            width: w,
            height: h,
            fx,
            fy,
            cx: pick(f.intr.cx, t.intr.cx).unwrap_or(w as f64 * 0.5),
            cy: pick(f.intr.cy, t.intr.cy).unwrap_or(h as f64 * 0.5),
            camera_to_world: opengl_to_opencv(m),
        };
        if !cam.pose_is_rigid(1e-3) {
            return Err(Error::new(path, format!("frame {i}: transform_matrix is not a finite rigid transform")));
        }
        out.push((cam, img, f.time));
    }
    Ok(out)
}

/// Reads transforms file(s) into views. Returns (views, frame count).
pub fn read(path: &Path) -> Result<(Vec<ImportedView>, usize)> {
    let mut all = parse_file(path, Split::Train)?;
    let fname = path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    if fname == "transforms_train.json" {
        for sib in ["transforms_val.json", "transforms_test.json"] {
            let p = path.with_file_name(sib);
            if p.is_file() {
                all.extend(parse_file(&p, Split::Test)?);
            }
        }
    }
    let has_time = all.iter().any(|v| v.2.is_some());
    if !has_time {
        let mut seen = std::collections::HashSet::new();
        for v in &mut all {
            // Camera names must be unique across splits (r_0 exists in train and test) and
            // across folders (x/r_0.png, y/r_0.png): one image, one camera.
            let base = if seen.contains(&v.0.name) {
                format!("{}_{}", if v.0.split == Split::Test { "test" } else { "train" }, v.0.name)
            } else {
                v.0.name.clone()
            };
            v.0.name = super::unique_name(&mut seen, base);
        }
        return Ok((all.into_iter().map(|(camera, image, _)| ImportedView { camera, image, frame: 0, undistort: None }).collect(), 1));
    }
    group_by_pose(path, all)
}

/// Groups timed frames into synchronised cameras (same pose and intrinsics).
fn group_by_pose(path: &Path, all: Vec<(Camera, PathBuf, Option<f64>)>) -> Result<(Vec<ImportedView>, usize)> {
    let mut times: Vec<f64> = all.iter().map(|v| v.2.unwrap_or(0.0)).collect();
    times.sort_by(|a, b| a.total_cmp(b));
    times.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let mut cams: Vec<Camera> = Vec::new();
    let mut views = Vec::new();
    for (mut cam, image, t) in all {
        let same = |c: &Camera| {
            (c.camera_to_world - cam.camera_to_world).to_cols_array().iter().all(|d| d.abs() < 1e-6)
                && c.fx == cam.fx
                && c.width == cam.width
        };
        let idx = match cams.iter().position(same) {
            Some(i) => i,
            None => {
                cam.name = format!("cam{:02}", cams.len());
                cams.push(cam.clone());
                cams.len() - 1
            }
        };
        let frame = times.iter().position(|x| (x - t.unwrap_or(0.0)).abs() < 1e-9).unwrap();
        views.push(ImportedView { camera: cams[idx].clone(), image, frame, undistort: None });
    }
    let n = times.len();
    if views.len() != cams.len() * n {
        return Err(Error::new(
            path,
            format!("frames with \"time\" do not form synchronised cameras: {} images for {} poses x {n} times (monocular moving-camera captures are not supported)", views.len(), cams.len()),
        ));
    }
    Ok((views, n))
}
