//! The scene directory of docs/INTERFACES.md and its validation.
//!
//! `Scene::open` parses scene.json and checks every referenced file once (existence, sizes,
//! dtype and shape, finiteness, frame contiguity) so that later stages can trust what they read.

use crate::arrays;
use crate::atomic;
use crate::error::{Error, Result};
use crate::images::{self, RgbImage};
use ndarray::{Array2, Array3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use uf_geom::{Camera, DMat4, Split};

/// What the monocular prior holds (scene.json `"mono_kind"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MonoKind {
    /// Relative inverse depth (Depth Anything V2 style): unknown scale and shift.
    Disparity,
    /// Relative depth: unknown scale and shift.
    Depth,
}

/// One camera in scene.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraJson {
    pub name: String,
    pub split: Split,
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// 4x4 row-major, OpenCV axes.
    pub camera_to_world: [[f64; 4]; 4],
}

impl CameraJson {
    pub fn to_camera(&self) -> Camera {
        let m = self.camera_to_world;
        Camera {
            name: self.name.clone(),
            split: self.split,
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            camera_to_world: DMat4::from_cols_array_2d(&m).transpose(),
        }
    }

    pub fn from_camera(c: &Camera) -> CameraJson {
        CameraJson {
            name: c.name.clone(),
            split: c.split,
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            camera_to_world: c.camera_to_world.transpose().to_cols_array_2d(),
        }
    }
}

/// scene.json. Unknown keys are kept (`extra`) so tools can extend the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneJson {
    pub version: u32,
    pub frames: usize,
    pub fps: f64,
    pub mono_kind: MonoKind,
    pub cameras: Vec<CameraJson>,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// Zero-padded 5-digit frame name.
pub fn frame_name(frame: usize) -> String {
    format!("{frame:05}")
}

/// Paths inside a scene directory.
#[derive(Clone, Debug)]
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    pub fn scene_json(&self) -> PathBuf {
        self.root.join("scene.json")
    }
    pub fn image(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("images").join(cam).join(format!("{}.png", frame_name(f)))
    }
    pub fn mono(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("mono").join(cam).join(format!("{}.npy", frame_name(f)))
    }
    pub fn reference(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("reference").join(cam).join(format!("{}.npy", frame_name(f)))
    }
    pub fn reference_conf(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("reference").join(cam).join(format!("{}.conf.npy", frame_name(f)))
    }
    pub fn gt_depth(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("gt/depth").join(cam).join(format!("{}.npy", frame_name(f)))
    }
    pub fn gt_flow(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("gt/flow").join(cam).join(format!("{}.npy", frame_name(f)))
    }
    /// Ground-truth world-space normals (synth scenes; H x W x 3).
    pub fn gt_normal(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("gt/normal").join(cam).join(format!("{}.npy", frame_name(f)))
    }
    /// The folder of the monocular priors (staged and swapped whole by `prepare`).
    pub fn mono_dir(&self) -> PathBuf {
        self.root.join("mono")
    }
    /// The folder of the reference geometry (staged and swapped whole).
    pub fn reference_dir(&self) -> PathBuf {
        self.root.join("reference")
    }
    /// Where importers and `prepare` put a sparse point reference (named in scene.json).
    pub const REFERENCE_POINTS: &'static str = "reference/points.ply";
    /// What `prepare` reports about the reference it wrote (triangulation, MASt3R import).
    pub fn reference_summary(&self) -> PathBuf {
        self.reference_dir().join("prepare.json")
    }
    /// The alpha (coverage) of an image imported from an RGBA source, 255 = opaque.
    pub fn alpha(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("alpha").join(cam).join(format!("{}.png", frame_name(f)))
    }
    pub fn gt_mask(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join("gt/mask").join(cam).join(format!("{}.png", frame_name(f)))
    }
    /// Optional sparse reference points (scene.json `"reference_points"`: a path relative to
    /// the scene, or absolute under `UNIFUSION_ALLOW_OUTSIDE_PATHS=1`).
    pub fn reference_points(&self, rel: &str) -> PathBuf {
        self.root.join(rel)
    }
}

/// Reference geometry of one (camera, frame): z-depth (0 = none) and confidence in [0, 1].
#[derive(Clone, Debug)]
pub struct Reference {
    pub depth: Array2<f32>,
    pub conf: Array2<f32>,
}

/// A validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub layout: Layout,
    pub json: SceneJson,
    pub cameras: Vec<Camera>,
}

fn read_scene_json(path: &Path) -> Result<SceneJson> {
    let text = crate::limits::read_text(path)?;
    serde_json::from_str(&text).map_err(|e| Error::new(path, format!("invalid scene.json: {e}")))
}

fn check_cameras(path: &Path, j: &SceneJson) -> Result<()> {
    if j.version != 1 {
        return Err(Error::new(path, format!("unsupported version {} (expected 1)", j.version)));
    }
    use crate::limits::{MAX_CAMERAS, MAX_FRAMES, MAX_SIDE};
    if j.frames == 0 || j.frames > MAX_FRAMES {
        return Err(Error::new(path, format!("\"frames\" must be between 1 and {MAX_FRAMES}, got {}", j.frames)));
    }
    if j.cameras.len() > MAX_CAMERAS {
        return Err(Error::new(path, format!("{} cameras is more than the {MAX_CAMERAS} supported", j.cameras.len())));
    }
    if !(j.fps.is_finite() && j.fps > 0.0) {
        return Err(Error::new(path, format!("\"fps\" must be positive, got {}", j.fps)));
    }
    let mut names = std::collections::HashSet::new();
    for c in &j.cameras {
        let who = format!("camera '{}'", c.name);
        if c.name.is_empty() || c.name.contains(['/', '\\']) || c.name.starts_with('.') {
            return Err(Error::new(path, format!("{who}: name must be non-empty, without '/' and not start with '.'")));
        }
        if !names.insert(c.name.as_str()) {
            return Err(Error::new(path, format!("{who}: duplicated camera name")));
        }
        if c.width == 0 || c.height == 0 || c.width > MAX_SIDE || c.height > MAX_SIDE {
            return Err(Error::new(
                path,
                format!("{who}: width and height must be between 1 and {MAX_SIDE}, got {}x{}", c.width, c.height),
            ));
        }
        crate::limits::image_size(path, c.width, c.height)?;
        if !(c.fx.is_finite() && c.fx > 0.0 && c.fy.is_finite() && c.fy > 0.0) {
            return Err(Error::new(path, format!("{who}: fx and fy must be positive and finite (fx={}, fy={})", c.fx, c.fy)));
        }
        if !(c.cx.is_finite() && c.cy.is_finite()) {
            return Err(Error::new(path, format!("{who}: cx and cy must be finite")));
        }
        if !c.to_camera().pose_is_rigid(1e-4) {
            return Err(Error::new(
                path,
                format!("{who}: camera_to_world is not a finite rigid transform (rotation must be orthonormal, det +1, last row 0 0 0 1)"),
            ));
        }
    }
    let n_train = j.cameras.iter().filter(|c| c.split == Split::Train).count();
    if n_train < 2 {
        return Err(Error::new(path, format!("needs at least two training cameras, found {n_train}")));
    }
    Ok(())
}

/// Checks that a per-camera folder holds exactly frames 0..n (no gaps, no extras).
fn check_frames_contiguous(dir: &Path, ext: &str, frames: usize) -> Result<()> {
    let Ok(rd) = std::fs::read_dir(dir) else { return Ok(()) };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(ext) else { continue };
        if stem.contains('.') {
            continue; // e.g. 00000.conf.npy
        }
        match stem.parse::<usize>() {
            Ok(f) if f < frames && stem.len() == 5 => {}
            Ok(f) => {
                return Err(Error::new(
                    dir.join(&name),
                    format!("frame {f} is outside the scene's {frames} frames (scene.json \"frames\" disagrees with the files)"),
                ))
            }
            Err(_) => {}
        }
    }
    Ok(())
}

/// Set to 1 to let scene.json name files outside the scene directory (absolute paths or
/// `..`): the documented opt-out of `check_confined`, for scenes that share data on purpose.
pub const ALLOW_OUTSIDE_PATHS: &str = "UNIFUSION_ALLOW_OUTSIDE_PATHS";

/// Paths that scene.json names must stay inside the scene directory: relative, without `..`
/// (a scene handed over by someone else must not make the tools read `/etc/passwd`), unless
/// `allow_outside` (`UNIFUSION_ALLOW_OUTSIDE_PATHS=1`).
fn check_confined(path: &Path, j: &SceneJson, allow_outside: bool) -> Result<()> {
    if let Some(v) = j.extra.get("reference_points") {
        let Some(rel) = v.as_str() else { return Err(Error::new(path, "\"reference_points\" must be a string")) };
        let p = Path::new(rel);
        let inside = !rel.is_empty() && p.components().all(|c| matches!(c, std::path::Component::Normal(_)));
        let allowed = inside || (allow_outside && !rel.is_empty());
        if !allowed {
            return Err(Error::new(
                path,
                format!("\"reference_points\" must be a relative path inside the scene directory, without '..' (set {ALLOW_OUTSIDE_PATHS}=1 to allow others)"),
            ));
        }
    }
    Ok(())
}

impl Scene {
    /// Opens and fully validates a scene directory.
    pub fn open(dir: &Path) -> Result<Scene> {
        let layout = Layout { root: dir.to_path_buf() };
        let jp = layout.scene_json();
        if !dir.is_dir() {
            return Err(Error::new(dir, "scene directory does not exist"));
        }
        let json = read_scene_json(&jp)?;
        check_cameras(&jp, &json)?;
        check_confined(&jp, &json, std::env::var(ALLOW_OUTSIDE_PATHS).is_ok_and(|v| v == "1"))?;
        let cameras = json.cameras.iter().map(|c| c.to_camera()).collect();
        let scene = Scene { layout, json, cameras };
        scene.validate_files()?;
        Ok(scene)
    }

    /// How many training cameras `dir`'s scene.json lists, read and checked without opening
    /// the scene's files (what `train` picks its preset and length by, before `open`).
    pub fn train_cameras(dir: &Path) -> Result<usize> {
        let jp = Layout { root: dir.to_path_buf() }.scene_json();
        let json = read_scene_json(&jp)?;
        check_cameras(&jp, &json)?;
        Ok(json.cameras.iter().filter(|c| c.split == Split::Train).count())
    }

    /// CRC-32 of scene.json as parsed (what checkpoints are tied to: cameras, frames, files).
    pub fn fingerprint(&self) -> u32 {
        crc32fast::hash(&serde_json::to_vec(&self.json).unwrap_or_default())
    }

    pub fn frames(&self) -> usize {
        self.json.frames
    }

    pub fn mono_kind(&self) -> MonoKind {
        self.json.mono_kind
    }

    pub fn root(&self) -> &Path {
        &self.layout.root
    }

    /// Indices of cameras in a split.
    pub fn split_indices(&self, split: Split) -> Vec<usize> {
        (0..self.cameras.len()).filter(|&i| self.cameras[i].split == split).collect()
    }

    pub fn train_indices(&self) -> Vec<usize> {
        self.split_indices(Split::Train)
    }

    /// Whether the scene carries monocular priors (a `mono/` folder). When it does, every
    /// training camera must have one for every frame.
    pub fn has_mono(&self) -> bool {
        self.layout.root.join("mono").is_dir()
    }

    /// Fails with a pointer to the first missing prior when the scene has none.
    pub fn require_mono(&self) -> Result<()> {
        if self.has_mono() {
            return Ok(());
        }
        let c = &self.cameras[self.train_indices()[0]];
        Err(Error::new(self.layout.mono(&c.name, 0), "missing monocular prior (the scene has no mono/ folder)"))
    }

    fn validate_files(&self) -> Result<()> {
        use rayon::prelude::*;
        let l = &self.layout;
        let n = self.frames();
        for c in &self.cameras {
            check_frames_contiguous(&l.root.join("images").join(&c.name), ".png", n)?;
            check_frames_contiguous(&l.root.join("mono").join(&c.name), ".npy", n)?;
        }
        // Every file is decoded once, in parallel; the first error in (camera, frame) order wins
        // so the message does not depend on thread timing.
        let jobs: Vec<(usize, usize)> = (0..self.cameras.len()).flat_map(|c| (0..n).map(move |f| (c, f))).collect();
        let results: Vec<Result<()>> = jobs.par_iter().map(|&(c, f)| self.validate_view(&self.cameras[c], f)).collect();
        results.into_iter().collect::<Result<Vec<()>>>()?;
        if let Some(rel) = self.reference_points_rel() {
            let p = l.reference_points(&rel);
            crate::ply::PointCloud::read(&p)?;
        }
        Ok(())
    }

    fn validate_view(&self, c: &Camera, f: usize) -> Result<()> {
        let l = &self.layout;
        let ip = l.image(&c.name, f);
        if !ip.is_file() {
            return Err(Error::new(&ip, "missing image"));
        }
        RgbImage::read(&ip, Some((c.width, c.height)))?;
        let mp = l.mono(&c.name, f);
        if (c.split == Split::Train && self.has_mono()) || mp.exists() {
            if !mp.is_file() {
                return Err(Error::new(&mp, "missing monocular prior"));
            }
            let m = arrays::read_f32_2d(&mp, Some((c.height, c.width)))?;
            arrays::check_finite(&mp, m.as_slice().unwrap())?;
            if self.json.mono_kind == MonoKind::Depth && m.iter().any(|&v| v < 0.0) {
                return Err(Error::new(&mp, "negative value in a depth prior"));
            }
        }
        self.validate_optional(c, f)
    }

    fn validate_optional(&self, c: &Camera, f: usize) -> Result<()> {
        let l = &self.layout;
        let shape = (c.height, c.width);
        let rp = l.reference(&c.name, f);
        if rp.exists() {
            let r = arrays::read_f32_2d(&rp, Some(shape))?;
            arrays::check_finite(&rp, r.as_slice().unwrap())?;
            if r.iter().any(|&v| v < 0.0) {
                return Err(Error::new(&rp, "negative reference depth (0 marks no reference)"));
            }
            let cp = l.reference_conf(&c.name, f);
            if cp.exists() {
                let k = arrays::read_f32_2d(&cp, Some(shape))?;
                arrays::check_finite(&cp, k.as_slice().unwrap())?;
                if k.iter().any(|&v| !(0.0..=1.0).contains(&v)) {
                    return Err(Error::new(&cp, "confidence outside [0, 1]"));
                }
            }
        }
        let gp = l.gt_depth(&c.name, f);
        if gp.exists() {
            let g = arrays::read_f32_2d(&gp, Some(shape))?;
            arrays::check_finite(&gp, g.as_slice().unwrap())?;
        }
        let fp = l.gt_flow(&c.name, f);
        if fp.exists() {
            arrays::read_f32_3d(&fp, Some((c.height, c.width, 2)))?;
        }
        let mp = l.gt_mask(&c.name, f);
        if mp.exists() {
            images::read_mask(&mp, Some((c.width, c.height)))?;
        }
        Ok(())
    }

    /// scene.json's `reference_points` path (relative to the scene), if any.
    pub fn reference_points_rel(&self) -> Option<String> {
        self.json.extra.get("reference_points").and_then(|v| v.as_str()).map(str::to_string)
    }

    pub fn image(&self, cam: usize, f: usize) -> Result<RgbImage> {
        let c = &self.cameras[cam];
        RgbImage::read(&self.layout.image(&c.name, f), Some((c.width, c.height)))
    }

    pub fn mono(&self, cam: usize, f: usize) -> Result<Array2<f32>> {
        let c = &self.cameras[cam];
        arrays::read_f32_2d(&self.layout.mono(&c.name, f), Some((c.height, c.width)))
    }

    /// Dense reference depth and confidence (confidence 1 where the file is absent), if present.
    pub fn reference(&self, cam: usize, f: usize) -> Result<Option<Reference>> {
        let c = &self.cameras[cam];
        let p = self.layout.reference(&c.name, f);
        if !p.exists() {
            return Ok(None);
        }
        let depth = arrays::read_f32_2d(&p, Some((c.height, c.width)))?;
        let cp = self.layout.reference_conf(&c.name, f);
        let conf = if cp.exists() {
            arrays::read_f32_2d(&cp, Some((c.height, c.width)))?
        } else {
            depth.mapv(|d| if d > 0.0 { 1.0 } else { 0.0 })
        };
        Ok(Some(Reference { depth, conf }))
    }

    /// Sparse reference points (scene.json "reference_points"), if any.
    pub fn reference_points(&self) -> Result<Option<crate::ply::PointCloud>> {
        match self.reference_points_rel() {
            Some(rel) => crate::ply::PointCloud::read(&self.layout.reference_points(&rel)).map(Some),
            None => Ok(None),
        }
    }

    /// The reference points as one canonical set: one point per track (at its earliest frame)
    /// when the file has a `track` column (4-D tracks from `prepare --reference triangulate`),
    /// else the points of `frame` when it has a `frame` column, else all of them; with their
    /// colours when the file has them.
    pub fn reference_points_canonical(&self, frame: usize) -> Result<Option<(Vec<[f64; 3]>, Option<Vec<[u8; 3]>>)>> {
        let Some(rel) = self.reference_points_rel() else { return Ok(None) };
        let path = self.layout.reference_points(&rel);
        let t = crate::ply::read_vertices(&path)?;
        let col = |n: &str| t.column(n).ok_or_else(|| Error::new(&path, format!("PLY vertex has no '{n}' property")));
        let (x, y, z) = (col("x")?, col("y")?, col("z")?);
        let finite = |i: usize| x[i].is_finite() && y[i].is_finite() && z[i].is_finite();
        let keep: Vec<usize> = match (t.column("track"), t.column("frame")) {
            (Some(track), fcol) => {
                let mut first: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
                for i in (0..t.len()).filter(|&i| finite(i)) {
                    let key = track[i].round() as i64;
                    let f = |j: usize| fcol.map_or(0.0, |f| f[j]);
                    let e = first.entry(key).or_insert(i);
                    if f(i) < f(*e) {
                        *e = i;
                    }
                }
                first.into_values().collect()
            }
            (None, Some(f)) => (0..t.len()).filter(|&i| finite(i) && f[i].round() as i64 == frame as i64).collect(),
            (None, None) => (0..t.len()).filter(|&i| finite(i)).collect(),
        };
        let pts = keep.iter().map(|&i| [x[i] as f64, y[i] as f64, z[i] as f64]).collect();
        let rgb = t.rgb.as_ref().map(|c| keep.iter().map(|&i| c[i]).collect());
        Ok(Some((pts, rgb)))
    }

    /// The alpha of an image whose source had one (`alpha/`), with the colour scene.json's
    /// `"background"` says the image was flattened onto; None without an alpha file.
    pub fn alpha(&self, cam: usize, f: usize) -> Result<Option<(Vec<f32>, [f32; 3])>> {
        let c = &self.cameras[cam];
        let p = self.layout.alpha(&c.name, f);
        if !p.exists() {
            return Ok(None);
        }
        let alpha = images::read_grey(&p, Some((c.width, c.height)))?;
        let bad = || Error::new(self.layout.scene_json(), "\"background\" must be three numbers in [0, 1] when alpha/ exists");
        let bg = self.json.extra.get("background").and_then(|v| v.as_array()).ok_or_else(bad)?;
        let bg: Vec<f32> = bg.iter().filter_map(|v| v.as_f64()).filter(|v| (0.0..=1.0).contains(v)).map(|v| v as f32).collect();
        let bg: [f32; 3] = bg.try_into().map_err(|_| bad())?;
        Ok(Some((alpha, bg)))
    }

    /// The image as it would look over `bg`: re-composited from its alpha when it has one
    /// (`alpha/`) and was flattened onto another colour, else `image` as stored; with that
    /// alpha, so that a caller that needs it too reads it once.
    pub fn image_over(&self, cam: usize, f: usize, bg: [f32; 3]) -> Result<(RgbImage, Option<Vec<f32>>)> {
        let img = self.image(cam, f)?;
        Ok(match self.alpha(cam, f)? {
            Some((alpha, from)) if from != bg => {
                let mut data = Vec::new();
                images::recomposite(&img.data, &alpha, from, bg, &mut data);
                (RgbImage { data, ..img }, Some(alpha))
            }
            Some((alpha, _)) => (img, Some(alpha)),
            None => (img, None),
        })
    }

    pub fn gt_depth(&self, cam: usize, f: usize) -> Result<Option<Array2<f32>>> {
        let c = &self.cameras[cam];
        let p = self.layout.gt_depth(&c.name, f);
        p.exists().then(|| arrays::read_f32_2d(&p, Some((c.height, c.width)))).transpose()
    }

    pub fn gt_flow(&self, cam: usize, f: usize) -> Result<Option<Array3<f32>>> {
        let c = &self.cameras[cam];
        let p = self.layout.gt_flow(&c.name, f);
        p.exists().then(|| arrays::read_f32_3d(&p, Some((c.height, c.width, 2)))).transpose()
    }

    pub fn gt_mask(&self, cam: usize, f: usize) -> Result<Option<Vec<bool>>> {
        let c = &self.cameras[cam];
        let p = self.layout.gt_mask(&c.name, f);
        p.exists().then(|| images::read_mask(&p, Some((c.width, c.height)))).transpose()
    }
}

/// Writes scene.json atomically.
pub fn write_scene_json(dir: &Path, json: &SceneJson) -> Result<()> {
    atomic::write_json(&dir.join("scene.json"), json)
}

#[cfg(test)]
mod confined_tests {
    use super::*;

    #[test]
    fn scene_paths_stay_inside_unless_the_opt_out_is_set() {
        let with = |rel: &str| -> SceneJson {
            let mut j: SceneJson =
                serde_json::from_str(r#"{"version": 1, "frames": 1, "fps": 1.0, "mono_kind": "depth", "cameras": []}"#).unwrap();
            j.extra.insert("reference_points".into(), rel.into());
            j
        };
        let p = Path::new("scene.json");
        assert!(check_confined(p, &with("points.ply"), false).is_ok());
        for bad in ["/etc/passwd", "../../x.ply", "a/../../b.ply", ""] {
            let e = check_confined(p, &with(bad), false).unwrap_err().to_string();
            assert!(e.contains("inside the scene") && e.contains(ALLOW_OUTSIDE_PATHS), "{bad}: {e}");
        }
        assert!(check_confined(p, &with("/data/shared/points.ply"), true).is_ok());
        assert!(check_confined(p, &with("../shared/points.ply"), true).is_ok());
        assert!(check_confined(p, &with(""), true).is_err());
    }
}
