//! The ground-truth benchmark generator (docs/METHOD.md §4): a textured room with props and moving
//! actors (an articulated figure, a spinning box, optionally a skinned glTF model), a ring of
//! training cameras with held-out cameras between them, rendered with exact depth, flow,
//! normals and dynamic masks, plus a simulated monocular prior and reference geometry.
//! Deterministic from the seed: every (camera, frame) draws from its own seeded generator.

pub mod figure;
pub mod gltf_actor;
pub mod mesh;
pub mod prior;
pub mod prior_errors;
pub mod raster;
pub mod texture;
pub mod world;

use ndarray::{Array2, Array3};
use prior::{Difficulty, ViewPrior, WorldError};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use uf_io::scene::{write_scene_json, CameraJson, Layout, MonoKind, SceneJson};
use uf_io::{arrays, images, RgbImage};

/// Generator settings; `preset` fills the sizes, explicit fields override.
#[derive(Clone, Debug)]
pub struct SynthConfig {
    pub seed: u64,
    pub cams: usize,
    pub test_cams: usize,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub difficulty: String,
    pub figure: bool,
    pub actor_gltf: Option<PathBuf>,
    /// Colour supersampling factor per axis.
    pub supersample: usize,
    /// Extra error families of the monocular prior (`prior_errors::NAMES`); none by default.
    pub prior_errors: Vec<String>,
}

impl SynthConfig {
    /// `tiny` (tests, ~1 s), `small`, `default` (4 + 4 cameras, 24 frames, 160x120).
    pub fn preset(name: &str) -> Option<SynthConfig> {
        let (cams, test_cams, frames, width, height) = match name {
            "tiny" => (3, 1, 4, 64, 48),
            "small" => (4, 2, 12, 128, 96),
            "default" => (4, 4, 24, 160, 120),
            _ => return None,
        };
        Some(SynthConfig {
            seed: 0,
            cams,
            test_cams,
            frames,
            width,
            height,
            fps: 15.0,
            difficulty: "medium".into(),
            figure: true,
            actor_gltf: None,
            supersample: 3,
            prior_errors: Vec::new(),
        })
    }
}

fn seeded(seed: u64, a: u64, b: u64) -> Pcg64 {
    Pcg64::seed_from_u64(seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// What was generated.
pub struct SynthReport {
    pub jobs: usize,
    pub cameras: usize,
    pub frames: usize,
    pub gltf_animation: Option<String>,
}

/// Generates a scene into `out`.
/// `tick` is called once per finished (camera, frame), from worker threads.
pub fn generate(cfg: &SynthConfig, out: &Path, tick: &(dyn Fn() + Sync)) -> Result<SynthReport, String> {
    let diff = Difficulty::named(&cfg.difficulty).ok_or_else(|| format!("unknown difficulty '{}' (easy, medium, hard)", cfg.difficulty))?;
    if cfg.cams < 2 || cfg.frames == 0 || cfg.width < 8 || cfg.height < 8 {
        return Err("need at least 2 cameras, 1 frame and an 8x8 image".into());
    }
    let mut rng = seeded(cfg.seed, 1, 0);
    let world = world::World::build(&mut rng, cfg.actor_gltf.as_deref(), cfg.figure)?;
    let cams = world::camera_ring(cfg.cams, cfg.test_cams, cfg.width, cfg.height, &mut rng);
    let view_priors: Vec<ViewPrior> = cams.iter().map(|_| ViewPrior::draw(&diff, &mut rng)).collect();
    let werr = WorldError::draw(&mut rng);
    // Families draw from streams of their own (seeded 1000 + view): the base scene is the same
    // with or without them.
    let families = cfg.prior_errors.iter().map(|n| prior_errors::Family::named(n)).collect::<Result<Vec<_>, _>>()?;
    let view_errors: Vec<prior_errors::ViewErrors> = (0..cams.len())
        .map(|ci| prior_errors::ViewErrors::draw(&families, diff.bias_amp, &mut seeded(cfg.seed, 1000 + ci as u64, 0)))
        .collect();
    let layout = Layout { root: out.to_path_buf() };
    let dt = 1.0 / cfg.fps;
    let meshes: Vec<mesh::Mesh> = (0..cfg.frames).into_par_iter().map(|f| world.mesh(f as f64 * dt, dt)).collect();
    let jobs: Vec<(usize, usize)> = (0..cams.len()).flat_map(|c| (0..cfg.frames).map(move |f| (c, f))).collect();
    jobs.par_iter().try_for_each(|&(ci, f)| -> Result<(), String> {
        let cam = &cams[ci];
        let (w, h) = (cam.width, cam.height);
        let tris = &meshes[f].tris;
        let g = raster::render(cam, tris, &world.materials, 1);
        let color = raster::render(cam, tris, &world.materials, cfg.supersample.max(1));
        let e = |r: uf_io::Result<()>| r.map_err(|e| e.to_string());
        e(RgbImage { width: w, height: h, data: raster::resolve_srgb(&color, cfg.supersample.max(1)) }.write(&layout.image(&cam.name, f)))?;
        e(arrays::write_f32_2d(&layout.gt_depth(&cam.name, f), &arrays::from_vec(h, w, g.depth.clone())))?;
        let mut flow = Array3::<f32>::zeros((h, w, 2));
        let mut normal = Array3::<f32>::zeros((h, w, 3));
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if g.depth[i] > 0.0 {
                    if let Some((uv, _)) = cam.project(g.next[i]) {
                        flow[[y, x, 0]] = (uv.x - (x as f64 + 0.5)) as f32;
                        flow[[y, x, 1]] = (uv.y - (y as f64 + 0.5)) as f32;
                    }
                    for k in 0..3 {
                        normal[[y, x, k]] = g.normal[i][k] as f32;
                    }
                }
            }
        }
        e(arrays::write_f32_3d(&layout.gt_flow(&cam.name, f), &flow))?;
        e(arrays::write_f32_3d(&layout.gt_normal(&cam.name, f), &normal))?;
        e(images::write_mask(&layout.gt_mask(&cam.name, f), w, h, &g.dynamic))?;
        let mut r = seeded(cfg.seed, 2 + ci as u64, f as u64);
        let mut mono = prior::mono_prior(&g.depth, w, h, f as f64 * dt, &view_priors[ci], &diff, &mut r);
        if !families.is_empty() {
            view_errors[ci].apply(&mut mono, &g.dynamic, w, h, f as f64 * dt, &mut seeded(cfg.seed, 5000 + ci as u64, f as u64));
        }
        e(arrays::write_f32_2d(&layout.mono(&cam.name, f), &arrays::from_vec(h, w, mono)))?;
        let hole_seed = cfg.seed.wrapping_mul(31).wrapping_add((ci * 1000 + f) as u64);
        let (rd, rc) = prior::reference(cam, &g.depth, &g.dynamic, &werr, &diff, hole_seed, &mut r);
        e(arrays::write_f32_2d(&layout.reference(&cam.name, f), &Array2::from_shape_vec((h, w), rd).unwrap()))?;
        e(arrays::write_f32_2d(&layout.reference_conf(&cam.name, f), &Array2::from_shape_vec((h, w), rc).unwrap()))?;
        tick();
        Ok(())
    })?;
    let mut extra = serde_json::Map::new();
    extra.insert(
        "generator".into(),
        serde_json::json!({
            "tool": "unifusion synth",
            "seed": cfg.seed,
            "difficulty": cfg.difficulty,
            "figure": cfg.figure,
            "actor_gltf": cfg.actor_gltf.as_ref().map(|p| p.display().to_string()),
            "gltf_animation": world.gltf_animation(),
            "units": "metres, world Z up",
        }),
    );
    // Recorded only when used, so a scene without families keeps its scene.json (and its
    // fingerprint) byte for byte.
    if !cfg.prior_errors.is_empty() {
        if let Some(g) = extra.get_mut("generator").and_then(|g| g.as_object_mut()) {
            g.insert("prior_errors".into(), serde_json::json!(cfg.prior_errors));
        }
    }
    let json = SceneJson {
        version: 1,
        frames: cfg.frames,
        fps: cfg.fps,
        mono_kind: MonoKind::Disparity,
        cameras: cams.iter().map(CameraJson::from_camera).collect(),
        extra,
    };
    write_scene_json(out, &json).map_err(|e| e.to_string())?;
    Ok(SynthReport {
        jobs: jobs.len(),
        cameras: cams.len(),
        frames: cfg.frames,
        gltf_animation: world.gltf_animation().map(str::to_string),
    })
}
