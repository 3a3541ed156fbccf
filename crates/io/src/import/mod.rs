//! Importers from common capture formats into the scene directory of docs/INTERFACES.md.
//! Imported scenes are static (one frame) unless the source carries per-image time
//! (Dynamic 3D Gaussians captures, nerfstudio `time`, synchronised videos).

pub mod colmap;
pub mod d3dgs;
pub mod llff;
pub mod mast3r;
pub mod nerfstudio;
pub mod undistort;
pub mod video;

use crate::error::{Error, Result};
use crate::images::RgbImage;
use crate::scene::{write_scene_json, CameraJson, Layout, MonoKind, SceneJson};
use std::path::Path;
use uf_geom::Camera;

/// Background used when an RGBA source image is flattened to RGB.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Background {
    White,
    Black,
}

impl Background {
    /// The colour, as scene.json's `"background"` records it.
    pub fn rgb(self) -> [f32; 3] {
        if self == Background::White {
            [1.0; 3]
        } else {
            [0.0; 3]
        }
    }
}

/// Reads an image, compositing alpha onto `bg`.
pub fn read_flattened(path: &Path, bg: Background) -> Result<RgbImage> {
    Ok(read_with_alpha(path, bg)?.0)
}

/// Reads an image, compositing alpha onto `bg`, and its alpha when it has a channel that is not
/// opaque everywhere (replicated into the three channels, so that it is resampled as the
/// image is).
fn read_with_alpha(path: &Path, bg: Background) -> Result<(RgbImage, Option<RgbImage>)> {
    let img = image::open(path).map_err(|e| Error::new(path, format!("cannot read image: {e}")))?;
    let has_alpha = img.color().has_alpha();
    let rgba = img.to_rgba32f();
    let b = bg.rgb()[0];
    let (w, h) = (rgba.width() as usize, rgba.height() as usize);
    let data = rgba.pixels().flat_map(|p| {
        let a = p[3];
        [p[0] * a + b * (1.0 - a), p[1] * a + b * (1.0 - a), p[2] * a + b * (1.0 - a)]
    });
    let alpha = (has_alpha && rgba.pixels().any(|p| p[3] < 1.0)).then(|| RgbImage {
        width: w,
        height: h,
        data: rgba.pixels().flat_map(|p| [p[3]; 3]).collect(),
    });
    Ok((RgbImage { width: w, height: h, data: data.collect() }, alpha))
}

/// One imported view: its (pinhole) camera, source image path and frame index, and the
/// resampling from a distorted source image when there is one.
pub struct ImportedView {
    pub camera: Camera,
    pub image: std::path::PathBuf,
    pub frame: usize,
    pub undistort: Option<std::sync::Arc<undistort::Undistort>>,
}

/// `base`, or `base_2`, `base_3`, ... when an earlier view took it: distinct images never share
/// a camera name (write_scene merges views of one name as frames of one camera).
pub(crate) fn unique_name(seen: &mut std::collections::HashSet<String>, base: String) -> String {
    let mut name = base.clone();
    let mut k = 1;
    while !seen.insert(name.clone()) {
        k += 1;
        name = format!("{base}_{k}");
    }
    name
}

/// A camera name from an image path relative to its folder: the path without its extension,
/// folders joined by '_' ("a/r.png" -> "a_r"), so that same-named images in different folders
/// stay apart. Refuses paths that leave the folder (absolute, or with '..').
fn name_from_relative(p: &Path, rel: &str) -> Result<String> {
    let r = Path::new(rel);
    if !r.components().all(|c| matches!(c, std::path::Component::Normal(_) | std::path::Component::CurDir)) {
        return Err(Error::new(p, format!("image name '{rel}' leaves the image folder")));
    }
    let no_ext = r.with_extension("");
    let parts: Vec<String> = no_ext
        .components()
        .filter_map(|c| match c {
            std::path::Component::Normal(s) => Some(s.to_string_lossy().into_owned()),
            _ => None,
        })
        .collect();
    Ok(parts.join("_"))
}

/// Writes a scene directory from imported views (`frames` frames per camera, camera list in
/// first-seen order) with the given extra scene.json keys. Sources with a (not fully opaque)
/// alpha channel are flattened onto `bg`, their alpha goes to `alpha/` and scene.json records
/// `bg` as `"background"`, so that training can re-composite them onto another colour.
pub fn write_scene(
    out: &Path,
    views: &[ImportedView],
    frames: usize,
    fps: f64,
    bg: Background,
    extra: serde_json::Map<String, serde_json::Value>,
    downscale: usize,
) -> Result<SceneJson> {
    check_downscale(out, downscale)?;
    let layout = Layout { root: out.to_path_buf() };
    let mut cams: Vec<CameraJson> = Vec::new();
    let mut extra = extra;
    for v in views {
        let cam = downscaled(&v.camera, downscale);
        if !cams.iter().any(|c| c.name == cam.name) {
            cams.push(CameraJson::from_camera(&cam));
        }
        let (mut img, mut alpha) = read_with_alpha(&v.image, bg)?;
        if let Some(u) = &v.undistort {
            if (img.width, img.height) != u.src_size {
                return Err(Error::new(
                    &v.image,
                    format!("image is {}x{} but its calibration says {}x{}", img.width, img.height, u.src_size.0, u.src_size.1),
                ));
            }
            img = u.image(&img);
            alpha = alpha.map(|a| u.image(&a));
        }
        if (img.width, img.height) != (v.camera.width, v.camera.height) {
            return Err(Error::new(
                &v.image,
                format!("image is {}x{} but its camera says {}x{}", img.width, img.height, v.camera.width, v.camera.height),
            ));
        }
        shrink(img, cam.width, cam.height).write(&layout.image(&cam.name, v.frame))?;
        if let Some(a) = alpha {
            let a = shrink(a, cam.width, cam.height);
            let cover: Vec<f32> = a.data.chunks_exact(3).map(|p| p[0]).collect();
            crate::images::write_grey(&layout.alpha(&cam.name, v.frame), cam.width, cam.height, &cover)?;
            extra.insert("background".into(), serde_json::json!(bg.rgb()));
        }
    }
    let json = SceneJson { version: 1, frames, fps, mono_kind: MonoKind::Disparity, cameras: cams, extra };
    write_scene_json(out, &json)?;
    Ok(json)
}

/// What an import that kept its sources' alpha says about it.
fn alpha_note(json: &SceneJson) -> Vec<String> {
    match json.extra.get("background") {
        Some(bg) => vec![format!(
            "the images' alpha is kept in alpha/ (images/ holds them flattened onto {bg}); `train` uses it with random_background = true"
        )],
        None => vec![],
    }
}

/// `--downscale` must lie in 1..=64.
pub(crate) fn check_downscale(p: &Path, downscale: usize) -> Result<()> {
    if downscale == 0 || downscale > 64 {
        return Err(Error::new(p, format!("downscale {downscale} outside 1..=64")));
    }
    Ok(())
}

/// A camera shrunk by an integer factor: pixel (i + 0.5) maps to (i + 0.5) / s, so every
/// intrinsic divides by s.
pub(crate) fn downscaled(c: &Camera, s: usize) -> Camera {
    let mut cam = c.clone();
    let f = s as f64;
    (cam.width, cam.height) = ((c.width / s).max(1), (c.height / s).max(1));
    (cam.fx, cam.fy, cam.cx, cam.cy) = (c.fx / f, c.fy / f, c.cx / f, c.cy / f);
    cam
}

/// Area-filtered resize to (w, h) (identity when the size already matches).
pub(crate) fn shrink(img: RgbImage, w: usize, h: usize) -> RgbImage {
    if (img.width, img.height) == (w, h) {
        return img;
    }
    let buf = image::Rgb32FImage::from_raw(img.width as u32, img.height as u32, img.data).expect("buffer size");
    let small = image::imageops::resize(&buf, w as u32, h as u32, image::imageops::FilterType::Triangle);
    RgbImage { width: w, height: h, data: small.into_raw() }
}

/// Summary an importer prints.
#[derive(Debug, Default)]
pub struct ImportReport {
    pub cameras: usize,
    pub frames: usize,
    pub points: usize,
    pub notes: Vec<String>,
}

/// `unifusion import --nerfstudio <transforms.json>`.
pub fn import_nerfstudio(transforms: &Path, out: &Path, bg: Background, downscale: usize) -> Result<ImportReport> {
    let (views, frames) = nerfstudio::read(transforms)?;
    let mut extra = serde_json::Map::new();
    extra.insert("source".into(), format!("nerfstudio:{}", transforms.display()).into());
    let json = write_scene(out, &views, frames, 30.0, bg, extra, downscale)?;
    Ok(ImportReport { cameras: json.cameras.len(), frames, points: 0, notes: alpha_note(&json) })
}

/// Reads an RGB image and shrinks it by an integer factor (area-weighted, `Triangle` filter).
fn read_downscaled(path: &Path, factor: usize) -> Result<RgbImage> {
    let img = read_flattened(path, Background::Black)?;
    let (w, h) = ((img.width / factor).max(1), (img.height / factor).max(1));
    Ok(shrink(img, w, h))
}

/// `unifusion import --d3dgs <dir> [--frames A:B[:step]] [--downscale N]`: a Dynamic 3D
/// Gaussians capture (train / test cameras from the two metadata files); its foreground masks
/// become the scene's dynamic-region masks (`gt/mask/`), used to score the moving region.
pub fn import_d3dgs(root: &Path, out: &Path, frames: d3dgs::FrameRange, downscale: usize) -> Result<ImportReport> {
    check_downscale(root, downscale)?;
    let (cams, n) = d3dgs::read(root, frames)?;
    let layout = Layout { root: out.to_path_buf() };
    let mut jsons = Vec::new();
    let mut masks = 0;
    for c in &cams {
        let cam = downscaled(&c.camera, downscale);
        for (f, (img, mask)) in c.images.iter().zip(&c.masks).enumerate() {
            let im = read_downscaled(img, downscale)?;
            if (im.width, im.height) != (cam.width, cam.height) {
                return Err(Error::new(
                    img,
                    format!(
                        "image is {}x{} but the metadata gives {}x{} (after downscale {downscale})",
                        im.width, im.height, cam.width, cam.height
                    ),
                ));
            }
            im.write(&layout.image(&cam.name, f))?;
            if let Some(m) = mask {
                let mi = read_downscaled(m, downscale)?;
                if (mi.width, mi.height) != (cam.width, cam.height) {
                    return Err(Error::new(m, format!("mask is {}x{} but the image is {}x{}", mi.width, mi.height, cam.width, cam.height)));
                }
                let bits: Vec<bool> = mi.data.chunks(3).map(|p| p[0] > 0.5).collect();
                crate::images::write_mask(&layout.gt_mask(&cam.name, f), cam.width, cam.height, &bits)?;
                masks += 1;
            }
        }
        jsons.push(CameraJson::from_camera(&cam));
    }
    let mut extra = serde_json::Map::new();
    extra.insert("source".into(), format!("d3dgs:{}", root.display()).into());
    // Panoptic captures run at 30 frames per second.
    let json = SceneJson { version: 1, frames: n, fps: 30.0 / frames.step as f64, mono_kind: MonoKind::Disparity, cameras: jsons, extra };
    write_scene_json(out, &json)?;
    let notes = vec![format!("{masks} foreground masks written to gt/mask (the dynamic region)")];
    Ok(ImportReport { cameras: cams.len(), frames: n, points: 0, notes })
}

/// Image files in a folder, sorted by name (LLFF's ordering).
fn sorted_images(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::new(dir, format!("cannot list images: {e}")))?;
    let mut v: Vec<_> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().map(|e| matches!(e.to_string_lossy().to_lowercase().as_str(), "png" | "jpg" | "jpeg")).unwrap_or(false))
        .collect();
    v.sort();
    Ok(v)
}

/// `unifusion import --colmap <sparse dir> --images <dir> [--llff poses_bounds.npy]`.
/// Poses come from images.bin/txt, else from LLFF poses_bounds.npy (given, or found two levels
/// above the sparse dir). Intrinsics are rescaled to the size of the images found. Every
/// `test_every`-th image (0 = none) goes to the test split. Sparse points are written to
/// reference/points.ply.
pub fn import_colmap(
    sparse: &Path,
    images: &Path,
    llff_path: Option<&Path>,
    out: &Path,
    test_every: usize,
    size: Option<(usize, usize)>,
    downscale: usize,
) -> Result<ImportReport> {
    check_downscale(sparse, downscale)?;
    let model = colmap::read_model(sparse)?;
    let mut notes = Vec::new();
    for c in model.cameras.values() {
        notes.push(format!("COLMAP camera {}: {} {}x{} params {:?}", c.id, c.model, c.width, c.height, c.params));
        let k = c.intrinsics().map_err(|m| Error::new(sparse, m))?;
        if !k.lens.is_identity() {
            notes.push(format!("camera {}: {} distortion removed (images resampled to pinhole)", c.id, c.model));
        }
    }
    let split_of = |i: usize| if test_every > 0 && i.is_multiple_of(test_every) { uf_geom::Split::Test } else { uf_geom::Split::Train };
    // One pinhole camera (and resampling map) per (COLMAP camera, image size), shared by its images.
    let mut pinholes: std::collections::HashMap<(u32, usize, usize), undistort::Pinhole> = Default::default();
    let mut cam_from = |cc: &colmap::ColmapCamera, name: String, c2w: uf_geom::DMat4, img: &Path, i: usize| -> Result<(Camera, _)> {
        let (iw, ih) = image::image_dimensions(img).map_err(|e| Error::new(img, format!("cannot read image: {e}")))?;
        let found = (iw as usize, ih as usize);
        let ph = match pinholes.entry((cc.id, found.0, found.1)) {
            std::collections::hash_map::Entry::Occupied(e) => e.get().clone(),
            std::collections::hash_map::Entry::Vacant(e) => {
                let k = cc.intrinsics().map_err(|m| Error::new(sparse, m))?;
                e.insert(undistort::Pinhole::of(&k, (cc.width, cc.height), found, size)).clone()
            }
        };
        let (fx, fy, cx, cy) = ph.k;
        let camera = Camera { name, split: split_of(i), width: ph.size.0, height: ph.size.1, fx, fy, cx, cy, camera_to_world: c2w };
        Ok((camera, ph.remap))
    };
    let mut views = Vec::new();
    if !model.images.is_empty() {
        let mut ims = model.images.clone();
        ims.sort_by(|a, b| a.name.cmp(&b.name));
        let mut seen = std::collections::HashSet::new();
        for (i, im) in ims.iter().enumerate() {
            let stem = unique_name(&mut seen, name_from_relative(sparse, &im.name)?);
            let p = images.join(&im.name);
            if !p.is_file() {
                return Err(Error::new(&p, format!("image '{}' listed in the COLMAP model is missing", im.name)));
            }
            let cc = model.cameras.get(&im.camera_id).ok_or_else(|| {
                Error::new(sparse, format!("image '{}' refers to camera {}, which the model does not have", im.name, im.camera_id))
            })?;
            let (camera, undistort) = cam_from(cc, stem, im.camera_to_world(), &p, i)?;
            views.push(ImportedView { camera, image: p, frame: 0, undistort });
        }
    } else {
        let guess = sparse.parent().and_then(|p| p.parent()).map(|p| p.join("poses_bounds.npy"));
        let lp = llff_path.map(Path::to_path_buf).or(guess.filter(|p| p.is_file())).ok_or_else(|| {
            Error::new(sparse, "the COLMAP model has no images.bin/images.txt; give poses with --llff <poses_bounds.npy>")
        })?;
        let poses = llff::read_poses_bounds(&lp)?;
        let files = sorted_images(images)?;
        if files.len() != poses.len() {
            return Err(Error::new(&lp, format!("{} poses but {} images in {}", poses.len(), files.len(), images.display())));
        }
        if model.cameras.len() != 1 {
            notes.push("several COLMAP cameras with LLFF poses: using the first camera's intrinsics".into());
        }
        let cc = model.cameras.values().next().ok_or_else(|| Error::new(sparse, "the COLMAP model has no cameras"))?;
        notes.push(format!("poses from {}", lp.display()));
        for (i, (pose, f)) in poses.iter().zip(&files).enumerate() {
            let stem = f.file_stem().unwrap().to_string_lossy().into_owned();
            let (camera, undistort) = cam_from(cc, stem, pose.camera_to_world, f, i)?;
            views.push(ImportedView { camera, image: f.clone(), frame: 0, undistort });
        }
    }
    let mut extra = serde_json::Map::new();
    extra.insert("source".into(), format!("colmap:{}", sparse.display()).into());
    if !model.points.is_empty() {
        let pc = crate::ply::PointCloud {
            positions: model.points.iter().map(|p| [p.xyz[0] as f32, p.xyz[1] as f32, p.xyz[2] as f32]).collect(),
            colors: model.points.iter().map(|p| p.rgb).collect(),
        };
        pc.write(&crate::scene::Layout { root: out.to_path_buf() }.reference_points(crate::scene::Layout::REFERENCE_POINTS))?;
        extra.insert("reference_points".into(), crate::scene::Layout::REFERENCE_POINTS.into());
    }
    let json = write_scene(out, &views, 1, 1.0, Background::White, extra, downscale)?;
    let notes = notes.into_iter().chain(alpha_note(&json)).collect();
    Ok(ImportReport { cameras: json.cameras.len(), frames: 1, points: model.points.len(), notes })
}
