//! `unifusion render`: a trained model (or a static Gaussian PLY) to images or an orbit video.

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use uf_recon::eval::render_and_score;
use uf_recon::model_io::Model;

#[derive(clap::Args)]
pub struct RenderArgs {
    /// A static Gaussian PLY (with --camera).
    #[arg(long, conflicts_with = "model")]
    ply: Option<PathBuf>,
    /// camera.json holding one camera object as in scene.json.
    #[arg(long, requires = "ply")]
    camera: Option<PathBuf>,
    /// A trained model directory (with --scene).
    #[arg(long, requires = "scene")]
    model: Option<PathBuf>,
    #[arg(long)]
    scene: Option<PathBuf>,
    #[arg(long, default_value = "test", value_parser = ["test", "train"])]
    split: String,
    /// Frames to render (comma separated; default all).
    #[arg(long, value_delimiter = ',')]
    frames: Option<Vec<usize>>,
    #[arg(long)]
    out: PathBuf,
    /// Background colour: `trained` (the default) is the one the model was trained with
    /// (black for --ply); else white, black or r,g,b in [0, 1].
    #[arg(long, default_value = "trained")]
    background: String,
    /// Render a camera path around the scene instead (N views; PNG frames + orbit.gif, and
    /// orbit.mp4 when ffmpeg is installed), time
    /// advancing with the path.
    #[arg(long, requires = "model")]
    orbit: Option<usize>,
    /// Write into an --out that holds another kind of output, the renders of another scene or
    /// camera, or files of no run.
    #[arg(long)]
    force: bool,
}

fn run_orbit(scene: &uf_io::Scene, model: &Model, n: usize, bg: [f64; 3], out: &Path) -> Result<()> {
    let g0 = &model.gauss;
    let c = g0.mean.iter().fold(uf_geom::DVec3::ZERO, |a, m| a + uf_geom::DVec3::from_array(*m)) / g0.len().max(1) as f64;
    let train: Vec<uf_geom::Camera> = scene.train_indices().into_iter().map(|i| scene.cameras[i].clone()).collect();
    let cams = uf_geom::Camera::orbit(&train, c, n.max(2));
    let mut frames = Vec::new();
    for (i, cam) in cams.iter().enumerate() {
        let g = model.at(i % scene.frames());
        let r = uf_splat::render(&g, cam, &uf_splat::Settings::new(bg));
        let img = uf_io::RgbImage { width: cam.width, height: cam.height, data: r.rgb.iter().map(|&v| v as f32).collect() };
        img.write(&out.join(format!("orbit_{i:03}.png")))?;
        let rgba: Vec<u8> =
            img.data.chunks(3).flat_map(|p| [(p[0] * 255.0) as u8, (p[1] * 255.0) as u8, (p[2] * 255.0) as u8, 255]).collect();
        frames.push(image::Frame::from_parts(
            image::RgbaImage::from_raw(cam.width as u32, cam.height as u32, rgba).unwrap(),
            0,
            0,
            image::Delay::from_numer_denom_ms(100, 1),
        ));
    }
    let mut bytes = Vec::new();
    {
        let mut enc = image::codecs::gif::GifEncoder::new(&mut bytes);
        enc.set_repeat(image::codecs::gif::Repeat::Infinite).map_err(|e| anyhow::anyhow!("gif: {e}"))?;
        enc.encode_frames(frames).map_err(|e| anyhow::anyhow!("gif: {e}"))?;
    }
    uf_io::atomic::write_bytes(&out.join("orbit.gif"), &bytes)?;
    println!("rendered a {}-view orbit -> {}", cams.len(), out.join("orbit.gif").display());
    encode_mp4(out, "orbit_%03d.png", &out.join("orbit.mp4"));
    Ok(())
}

/// Encodes numbered PNG frames to H.264 MP4 with ffmpeg when it is installed (10 fps, as the
/// GIF); without ffmpeg the GIF and PNGs are the output.
fn encode_mp4(dir: &Path, pattern: &str, mp4: &Path) {
    let status = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "10", "-i"])
        .arg(dir.join(pattern))
        // yuv420p needs even sizes.
        .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(mp4)
        .stdout(std::process::Stdio::null())
        .status();
    match status {
        Ok(s) if s.success() => println!("  and {}", mp4.display()),
        Ok(s) => eprintln!("warning: ffmpeg failed ({s}); no {}", mp4.display()),
        Err(_) => println!("  (ffmpeg not found: no MP4)"),
    }
}

fn write_static(g: &uf_splat::Gaussians, cam: &uf_geom::Camera, out: &Path, bg: [f64; 3]) -> Result<()> {
    let r = uf_splat::render(g, cam, &uf_splat::Settings::new(bg));
    let (w, h) = (cam.width, cam.height);
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let img = uf_io::RgbImage { width: w, height: h, data: f(&r.rgb) };
    img.write(&out.join("rgb.png"))?;
    uf_io::arrays::write_f32_3d(&out.join("rgb.npy"), &ndarray::Array3::from_shape_vec((h, w, 3), f(&r.rgb)).unwrap())?;
    uf_io::arrays::write_f32_2d(&out.join("alpha.npy"), &uf_io::arrays::from_vec(h, w, f(&r.alpha)))?;
    let depth: Vec<f32> = r.depth_sum.iter().zip(&r.alpha).map(|(&d, &a)| if a > 1e-3 { (d / a) as f32 } else { 0.0 }).collect();
    uf_io::arrays::write_f32_2d(&out.join("depth.npy"), &uf_io::arrays::from_vec(h, w, depth))?;
    uf_io::arrays::write_f32_2d(&out.join("median_depth.npy"), &uf_io::arrays::from_vec(h, w, f(&r.median)))?;
    let normal: Vec<f32> = (0..w * h)
        .flat_map(|i| {
            let n = [r.normal_sum[3 * i], r.normal_sum[3 * i + 1], r.normal_sum[3 * i + 2]];
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
            n.map(|v| (v / l) as f32)
        })
        .collect();
    uf_io::arrays::write_f32_3d(&out.join("normal.npy"), &ndarray::Array3::from_shape_vec((h, w, 3), normal).unwrap())?;
    Ok(())
}

/// Writing into a model's folder is fine (export's default is <model>/frames), over the files
/// that make it loadable is not.
pub(crate) fn protect_model_files(out: &Path, model: &Path) -> Result<()> {
    for f in uf_io::layout::ModelDir::new(model).own_files() {
        uf_io::limits::output_outside(out, &f, "model file")?;
    }
    Ok(())
}

pub fn run_render(a: RenderArgs) -> Result<()> {
    let fixed = match a.background.as_str() {
        "trained" => None,
        other => Some(crate::parse_background(other)?),
    };
    for input in [&a.scene, &a.ply, &a.camera].into_iter().flatten() {
        uf_io::limits::output_outside(&a.out, input, "input")?;
    }
    if let Some(m) = &a.model {
        protect_model_files(&a.out, m)?;
    }
    if let (Some(ply), Some(cp)) = (&a.ply, &a.camera) {
        let g = uf_splat::Gaussians::read_ply(ply)?;
        let text = uf_io::limits::read_text(cp)?;
        let invalid = |e: serde_json::Error| anyhow::anyhow!("{}: invalid camera: {e}", cp.display());
        // One camera alone needs no name or split (they only order a scene's cameras).
        let mut v: serde_json::Value = serde_json::from_str(&text).map_err(invalid)?;
        if let Some(o) = v.as_object_mut() {
            o.entry("name").or_insert_with(|| "camera".into());
            o.entry("split").or_insert_with(|| "test".into());
        }
        let cj: uf_io::scene::CameraJson = serde_json::from_value(v).map_err(invalid)?;
        let cam = cj.to_camera();
        if !(cam.fx > 0.0 && cam.fy > 0.0 && cam.width > 0 && cam.height > 0 && cam.pose_is_rigid(1e-4)) {
            bail!("{}: camera must have positive fx, fy, size and a rigid camera_to_world", cp.display());
        }
        uf_io::limits::image_size(cp, cam.width, cam.height)?;
        let _claim = uf_io::run_dir::claim(&a.out, "render", cp, uf_io::run_dir::file_fingerprint(cp)?, a.force)?;
        write_static(&g, &cam, &a.out, fixed.unwrap_or([0.0; 3]))?;
        println!("rendered {} splats -> {}", g.len(), a.out.display());
        return Ok(());
    }
    let (Some(md), Some(sd)) = (&a.model, &a.scene) else {
        bail!("give --ply <file> --camera <camera.json>, or --model <dir> --scene <dir>")
    };
    let scene = uf_io::Scene::open(sd)?;
    let model = Model::load(md)?;
    let bg = fixed.unwrap_or(model.background);
    let _claim = uf_io::run_dir::claim(&a.out, "render", sd, scene.fingerprint(), a.force)?;
    if let Some(n) = a.orbit {
        return run_orbit(&scene, &model, n, bg, &a.out);
    }
    let split = if a.split == "train" { uf_geom::Split::Train } else { uf_geom::Split::Test };
    let frames: Vec<usize> = a.frames.clone().unwrap_or_else(|| (0..scene.frames()).collect());
    if let Some(f) = frames.iter().find(|&&f| f >= scene.frames()) {
        bail!("frame {f} is outside the scene's {} frames", scene.frames());
    }
    let pairs: Vec<(usize, usize)> = frames.iter().flat_map(|&f| scene.split_indices(split).into_iter().map(move |c| (c, f))).collect();
    let m = render_and_score(&scene, &model, &pairs, bg, Some(&a.out))?;
    println!("rendered {} images -> {} (PSNR {:.2}, SSIM {:.3})", m.images, a.out.display(), m.psnr, m.ssim);
    Ok(())
}
