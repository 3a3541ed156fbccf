//! The Dynamic 3D Gaussians layout (Luiten et al.; the CMU Panoptic captures as they prepare
//! them): `train_meta.json` and `test_meta.json`, each with `w`, `h` and per frame, per camera
//! `k` (3x3 intrinsics in pixels), `w2c` (4x4 world-to-camera, OpenCV axes), `fn` (image path
//! under `ims/`) and `cam_id`; foreground masks in `seg/` (same names, PNG). The cameras of the
//! train file are the training split, those of the test file the held-out cameras; cameras are
//! fixed over time, so each camera's pose comes from its first frame in the selection.

use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use uf_geom::{Camera, DMat4, Split};

/// Upper bounds against hostile metadata (the largest published captures are far below them).
const MAX_FRAMES: usize = 100_000;
const MAX_CAMERAS: usize = 1_000;

#[derive(Deserialize)]
struct Meta {
    w: usize,
    h: usize,
    k: Vec<Vec<[[f64; 3]; 3]>>,
    w2c: Vec<Vec<[[f64; 4]; 4]>>,
    #[serde(rename = "fn")]
    files: Vec<Vec<String>>,
    cam_id: Vec<Vec<serde_json::Value>>,
}

/// A selection of frames A:B:step (B exclusive; the whole sequence by default).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    pub start: usize,
    pub end: Option<usize>,
    pub step: usize,
}

impl FrameRange {
    pub const ALL: FrameRange = FrameRange { start: 0, end: None, step: 1 };

    /// Parses `A:B` or `A:B:step` (either bound may be empty).
    pub fn parse(s: &str) -> std::result::Result<FrameRange, String> {
        let parts: Vec<&str> = s.split(':').collect();
        if parts.len() < 2 || parts.len() > 3 {
            return Err(format!("frames '{s}': expected A:B or A:B:step"));
        }
        let num = |p: &str, what: &str| -> std::result::Result<Option<usize>, String> {
            if p.is_empty() {
                Ok(None)
            } else {
                p.parse().map(Some).map_err(|_| format!("frames '{s}': {what} '{p}' is not a non-negative integer"))
            }
        };
        let start = num(parts[0], "start")?.unwrap_or(0);
        let end = num(parts[1], "end")?;
        let step = if parts.len() == 3 { num(parts[2], "step")?.unwrap_or(1) } else { 1 };
        if step == 0 {
            return Err(format!("frames '{s}': step must be at least 1"));
        }
        if end.is_some_and(|e| e <= start) {
            return Err(format!("frames '{s}': end must be greater than start"));
        }
        Ok(FrameRange { start, end, step })
    }

    /// The selected indices of a sequence of `n` frames.
    pub fn select(&self, n: usize) -> Vec<usize> {
        (self.start..self.end.unwrap_or(n).min(n)).step_by(self.step).collect()
    }
}

/// One camera of the capture and, per selected frame, its image and mask paths.
pub struct D3dgsCamera {
    pub camera: Camera,
    pub images: Vec<PathBuf>,
    pub masks: Vec<Option<PathBuf>>,
}

fn read_meta(path: &Path) -> Result<Meta> {
    let len = std::fs::metadata(path).map_err(|e| Error::new(path, format!("cannot read: {e}")))?.len();
    if len > 512 << 20 {
        return Err(Error::new(path, format!("metadata file of {len} bytes is implausibly large")));
    }
    let text = crate::limits::read_text(path)?;
    let m: Meta = serde_json::from_str(&text).map_err(|e| Error::new(path, format!("invalid Dynamic 3D Gaussians metadata: {e}")))?;
    let n = m.files.len();
    if n == 0 || n > MAX_FRAMES {
        return Err(Error::new(path, format!("{n} frames (expected 1..={MAX_FRAMES})")));
    }
    if m.k.len() != n || m.w2c.len() != n || m.cam_id.len() != n {
        return Err(Error::new(path, "'k', 'w2c', 'fn' and 'cam_id' must list the same frames"));
    }
    if m.w == 0 || m.h == 0 || m.w > 16_384 || m.h > 16_384 {
        return Err(Error::new(path, format!("image size {}x{} outside 1..=16384", m.w, m.h)));
    }
    Ok(m)
}

/// Reads the cameras of one metadata file at the selected frames.
fn read_split(root: &Path, file: &str, split: Split, frames: FrameRange) -> Result<(Vec<D3dgsCamera>, usize)> {
    let path = root.join(file);
    let m = read_meta(&path)?;
    let sel = frames.select(m.files.len());
    if sel.is_empty() {
        return Err(Error::new(&path, format!("the frame selection leaves no frame of {}", m.files.len())));
    }
    let ncam = m.files[sel[0]].len();
    if ncam == 0 || ncam > MAX_CAMERAS {
        return Err(Error::new(&path, format!("{ncam} cameras in frame {} (expected 1..={MAX_CAMERAS})", sel[0])));
    }
    let mut out = Vec::with_capacity(ncam);
    for c in 0..ncam {
        let f0 = sel[0];
        let bad = |what: &str| Error::new(&path, format!("frame {f0}, camera {c}: {what}"));
        let k = m.k[f0].get(c).ok_or_else(|| bad("no 'k'"))?;
        let w2c = m.w2c[f0].get(c).ok_or_else(|| bad("no 'w2c'"))?;
        let id = m.cam_id[f0].get(c).ok_or_else(|| bad("no 'cam_id'"))?;
        let id = id
            .as_u64()
            .map(|v| v.to_string())
            .or_else(|| id.as_str().map(str::to_string))
            .ok_or_else(|| bad("'cam_id' is neither a number nor a string"))?;
        if id.is_empty() || id.contains(['/', '\\']) || id.starts_with('.') {
            return Err(bad(&format!("camera id '{id}' cannot name a folder")));
        }
        let c2w = DMat4::from_cols_array_2d(w2c).transpose().inverse();
        let camera = Camera {
            name: format!("cam{id}"),
            split,
            width: m.w,
            height: m.h,
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            camera_to_world: c2w,
        };
        let focal_ok = camera.fx > 0.0 && camera.fy > 0.0 && camera.fx.is_finite() && camera.fy.is_finite();
        if !camera.pose_is_rigid(1e-3) || !focal_ok {
            return Err(bad("'w2c' is not a rigid transform or 'k' has no positive focal length"));
        }
        let mut images = Vec::with_capacity(sel.len());
        let mut masks = Vec::with_capacity(sel.len());
        for &f in &sel {
            let name = m.files[f].get(c).ok_or_else(|| Error::new(&path, format!("frame {f} lists no image for camera {c}")))?;
            if name.contains("..") || Path::new(name).is_absolute() {
                return Err(Error::new(&path, format!("frame {f}: image path '{name}' leaves ims/")));
            }
            let img = root.join("ims").join(name);
            if !img.is_file() {
                return Err(Error::new(&img, "image listed in the metadata is missing"));
            }
            let seg = root.join("seg").join(Path::new(name).with_extension("png"));
            images.push(img);
            masks.push(seg.is_file().then_some(seg));
        }
        out.push(D3dgsCamera { camera, images, masks });
    }
    Ok((out, sel.len()))
}

/// Reads the train and test cameras of a Dynamic 3D Gaussians capture; returns them and the
/// number of selected frames.
pub fn read(root: &Path, frames: FrameRange) -> Result<(Vec<D3dgsCamera>, usize)> {
    let (mut cams, n) = read_split(root, "train_meta.json", Split::Train, frames)?;
    if root.join("test_meta.json").is_file() {
        let (test, nt) = read_split(root, "test_meta.json", Split::Test, frames)?;
        if nt != n {
            return Err(Error::new(root.join("test_meta.json"), format!("{nt} frames selected but the train file gives {n}")));
        }
        cams.extend(test);
    }
    let mut names = std::collections::HashSet::new();
    for c in &cams {
        if !names.insert(c.camera.name.clone()) {
            return Err(Error::new(root, format!("camera {} appears twice", c.camera.name)));
        }
    }
    Ok((cams, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_parse_and_select() {
        assert_eq!(FrameRange::parse("0:30").unwrap().select(150), (0..30).collect::<Vec<_>>());
        assert_eq!(FrameRange::parse("10:20:5").unwrap().select(150), vec![10, 15]);
        assert_eq!(FrameRange::parse(":").unwrap().select(4), vec![0, 1, 2, 3]);
        assert_eq!(FrameRange::parse("2::2").unwrap().select(7), vec![2, 4, 6]);
        assert!(FrameRange::parse("5:5").unwrap_err().contains("greater"));
        assert!(FrameRange::parse("0:4:0").unwrap_err().contains("step"));
        assert!(FrameRange::parse("x:4").unwrap_err().contains("start"));
        assert!(FrameRange::parse("4").is_err());
    }
}
