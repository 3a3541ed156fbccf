//! Writing reference geometry into a scene: sparse z-depth + confidence maps per (training
//! camera, frame) as docs/INTERFACES.md `reference/`, the points as a PLY named by scene.json
//! `"reference_points"`, and checks of points against ground-truth depth on synth scenes.

use crate::triangulate::Point;
use glam::DVec3;
use ndarray::Array2;
use std::path::Path;
use uf_io::ply::{PointCloud, VertexTable};
use uf_io::{arrays, Error, Result, Scene};

/// Per training camera (in the order given), per frame: (z-depth, confidence).
pub type Maps = Vec<Vec<(Array2<f32>, Array2<f32>)>>;

fn empty_maps(scene: &Scene, cams: &[usize]) -> Maps {
    cams.iter()
        .map(|&c| {
            let (h, w) = (scene.cameras[c].height, scene.cameras[c].width);
            (0..scene.frames()).map(|_| (Array2::zeros((h, w)), Array2::zeros((h, w)))).collect()
        })
        .collect()
}

fn put(map: &mut (Array2<f32>, Array2<f32>), x: usize, y: usize, z: f32, conf: f32) {
    let d = &mut map.0[(y, x)];
    // Nearest point wins a pixel (the farther one is the occluded one).
    if *d == 0.0 || z < *d {
        *d = z;
        map.1[(y, x)] = conf;
    }
}

/// Triangulated points into the views that observed them (so visibility is known).
/// `cams[k]` is the scene camera index of the points' view index k.
pub fn maps_from_tracks(scene: &Scene, cams: &[usize], points: &[Point]) -> Maps {
    let mut maps = empty_maps(scene, cams);
    for p in points {
        for &(k, _) in &p.views {
            let cam = &scene.cameras[cams[k]];
            let Some((uv, z)) = cam.project(p.pos) else { continue };
            let (x, y) = (uv.x.floor(), uv.y.floor());
            if x >= 0.0 && y >= 0.0 && (x as usize) < cam.width && (y as usize) < cam.height && z > 0.0 {
                put(&mut maps[k][p.frame], x as usize, y as usize, z as f32, p.conf);
            }
        }
    }
    maps
}

/// Points each seen by one view (a dense point map's pixels: visibility known), into that view
/// only: `(view index into cams, frame or None for every frame, position, confidence)`.
pub fn maps_from_own_views(scene: &Scene, cams: &[usize], points: &[(usize, Option<usize>, DVec3, f32)]) -> Maps {
    let mut maps = empty_maps(scene, cams);
    for &(k, frame, p, conf) in points {
        let cam = &scene.cameras[cams[k]];
        let Some((uv, z)) = cam.project(p) else { continue };
        let (x, y) = (uv.x.floor(), uv.y.floor());
        if x < 0.0 || y < 0.0 || x as usize >= cam.width || y as usize >= cam.height || z <= 0.0 {
            continue;
        }
        let frames = frame.map_or(0..scene.frames(), |f| f..f + 1);
        for f in frames {
            put(&mut maps[k][f], x as usize, y as usize, z as f32, conf);
        }
    }
    maps
}

/// Points from elsewhere projected into every training camera, at their frame when `frames` is
/// given and at every frame otherwise (static points). Without observations, visibility comes
/// from a z-buffer: a point is kept only if no other point of that frame within 2 pixels is
/// more than 3 % nearer.
pub fn maps_from_cloud(scene: &Scene, cams: &[usize], positions: &[DVec3], conf: &[f32], frames: Option<&[usize]>) -> Maps {
    let mut maps = empty_maps(scene, cams);
    let Some(fr) = frames else {
        for (k, &c) in cams.iter().enumerate() {
            project_set(scene, c, positions, conf, |x, y, z, cf| (0..scene.frames()).for_each(|f| put(&mut maps[k][f], x, y, z, cf)));
        }
        return maps;
    };
    for f in 0..scene.frames() {
        let idx: Vec<usize> = (0..positions.len()).filter(|&i| fr[i] == f).collect();
        let pos: Vec<DVec3> = idx.iter().map(|&i| positions[i]).collect();
        let cf: Vec<f32> = idx.iter().map(|&i| conf[i]).collect();
        for (k, &c) in cams.iter().enumerate() {
            project_set(scene, c, &pos, &cf, |x, y, z, cf| put(&mut maps[k][f], x, y, z, cf));
        }
    }
    maps
}

/// Calls `keep(x, y, z, conf)` for each point of the set visible in camera `c` (z-buffer test).
fn project_set(scene: &Scene, c: usize, positions: &[DVec3], conf: &[f32], mut keep: impl FnMut(usize, usize, f32, f32)) {
    {
        let cam = &scene.cameras[c];
        let (w, h) = (cam.width, cam.height);
        let mut proj = Vec::new();
        let mut zbuf = vec![f32::INFINITY; w * h];
        for (i, p) in positions.iter().enumerate() {
            let Some((uv, z)) = cam.project(*p) else { continue };
            let (x, y) = (uv.x.floor(), uv.y.floor());
            if x < 0.0 || y < 0.0 || x as usize >= w || y as usize >= h || z <= 0.0 {
                continue;
            }
            let (x, y) = (x as usize, y as usize);
            zbuf[y * w + x] = zbuf[y * w + x].min(z as f32);
            proj.push((x, y, z as f32, conf[i]));
        }
        for (x, y, z, cf) in proj {
            let near = (y.saturating_sub(2)..(y + 3).min(h)).flat_map(|yy| (x.saturating_sub(2)..(x + 3).min(w)).map(move |xx| (xx, yy)));
            let occluded = near.into_iter().any(|(xx, yy)| zbuf[yy * w + xx] < 0.97 * z);
            if !occluded {
                keep(x, y, z, cf);
            }
        }
    }
}

/// Writes the maps for every frame of the given cameras and, when given, the point table as
/// `reference/points.ply` named in scene.json. The whole `reference/` folder is staged and
/// swapped in at the end (`uf_io::atomic::StagedDir`): an interrupted run leaves the previous
/// reference whole, never a mix of old and new maps; files it does not rewrite are kept.
pub fn write(scene: &Scene, cams: &[usize], maps: &Maps, points: Option<&VertexTable>) -> Result<()> {
    let staged = uf_io::atomic::StagedDir::new(&scene.layout.reference_dir())?;
    let l = uf_io::scene::Layout { root: staged.root.clone() };
    for (k, &c) in cams.iter().enumerate() {
        let name = &scene.cameras[c].name;
        for (f, (d, cf)) in maps[k].iter().enumerate() {
            arrays::write_f32_2d(&l.reference(name, f), d)?;
            arrays::write_f32_2d(&l.reference_conf(name, f), cf)?;
        }
    }
    let rel = uf_io::scene::Layout::REFERENCE_POINTS;
    if let Some(t) = points {
        uf_io::ply::write_vertices(&l.reference_points(rel), t)?;
    }
    // Maps of cameras not rewritten here (held-out cameras of a synth scene) stay.
    staged.keep_others()?;
    staged.commit()?;
    if points.is_some() {
        let mut json = scene.json.clone();
        json.extra.insert("reference_points".into(), serde_json::Value::String(rel.into()));
        uf_io::scene::write_scene_json(scene.root(), &json)?;
    }
    Ok(())
}

/// Triangulated points as a PLY table: x y z, confidence, frame, track, reprojection error.
pub fn table(points: &[Point]) -> VertexTable {
    let col = |f: &dyn Fn(&Point) -> f32| points.iter().map(f).collect::<Vec<f32>>();
    VertexTable {
        columns: vec![
            ("x".into(), col(&|p| p.pos.x as f32)),
            ("y".into(), col(&|p| p.pos.y as f32)),
            ("z".into(), col(&|p| p.pos.z as f32)),
            ("confidence".into(), col(&|p| p.conf)),
            ("frame".into(), col(&|p| p.frame as f32)),
            ("track".into(), col(&|p| p.track as f32)),
            ("reprojection_error".into(), col(&|p| p.reproj as f32)),
        ],
        rgb: None,
    }
}

/// Points with confidence and, when known, their frame.
pub type Points = (Vec<DVec3>, Vec<f32>, Option<Vec<usize>>);

/// Points from a PLY (x, y, z, optional `confidence` and `frame`) or a COLMAP sparse model
/// directory (static; confidence from the track length and reprojection error).
pub fn read_points(path: &Path, frames: usize) -> Result<Points> {
    if path.is_dir() {
        let m = uf_io::import::colmap::read_model(path)?;
        if m.points.is_empty() {
            return Err(Error::new(path, "COLMAP model has no points3D"));
        }
        let pos = m.points.iter().map(|p| DVec3::from_array(p.xyz)).collect();
        let conf = m.points.iter().map(|p| ((p.track_len as f32 / 5.0).min(1.0) / (1.0 + p.error as f32)).clamp(0.05, 1.0)).collect();
        return Ok((pos, conf, None));
    }
    let t = uf_io::ply::read_vertices(path)?;
    let cloud = PointCloud::read(path)?;
    let conf = match t.column("confidence") {
        Some(c) if c.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)) => c.to_vec(),
        Some(_) => return Err(Error::new(path, "'confidence' must be finite and in [0, 1]")),
        None => vec![1.0; cloud.positions.len()],
    };
    if cloud.positions.is_empty() {
        return Err(Error::new(path, "PLY has no points"));
    }
    let frame = match t.column("frame") {
        Some(c) if c.iter().all(|v| v.fract() == 0.0 && *v >= 0.0 && (*v as usize) < frames) => {
            Some(c.iter().map(|v| *v as usize).collect())
        }
        Some(_) => return Err(Error::new(path, format!("'frame' must be whole numbers below the scene's {frames} frames"))),
        None => None,
    };
    Ok((cloud.positions.iter().map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect(), conf, frame))
}

/// Point quality against ground-truth depth (synth scenes).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct GtCheck {
    pub observations: usize,
    pub median_abs_rel: f64,
    /// Fraction of observations within 5 % of the GT depth.
    pub within_5pct: f64,
    /// The image matches themselves: every ordered pair of a point's observations at its frame,
    /// the second against the true correspondence of the first (`uf_metrics::matches`).
    pub matches: Option<uf_metrics::matches::MatchCheck>,
}

/// Compares every observation's z-depth with the scene's GT depth at that pixel, and every
/// pair of observations with the true correspondence.
pub fn check_against_gt(scene: &Scene, cams: &[usize], points: &[Point]) -> Result<Option<GtCheck>> {
    let mut errs = Vec::new();
    let mut pairs = Vec::new();
    let mut cache: std::collections::HashMap<(usize, usize), Option<Vec<f32>>> = std::collections::HashMap::new();
    for p in points {
        for &(k, _) in &p.views {
            let c = cams[k];
            if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((c, p.frame)) {
                e.insert(scene.gt_depth(c, p.frame)?.map(|g| g.iter().copied().collect()));
            }
        }
        let gt = |k: usize| cache[&(cams[k], p.frame)].as_deref();
        for &(k, uv) in &p.views {
            let (cam, Some(g)) = (&scene.cameras[cams[k]], gt(k)) else { return Ok(None) };
            let Some((_, z)) = cam.project(p.pos) else { continue };
            if let Some(gz) = uf_metrics::matches::depth_at(cam, g, uv) {
                errs.push((z - gz).abs() / gz);
            }
            for &(k2, uv2) in p.views.iter().filter(|v| v.0 != k) {
                let (c2, Some(g2)) = (&scene.cameras[cams[k2]], gt(k2)) else { return Ok(None) };
                pairs.push(uf_metrics::matches::error_px(cam, g, uv, c2, g2, uv2));
            }
        }
    }
    if errs.is_empty() {
        return Ok(None);
    }
    errs.sort_by(f64::total_cmp);
    let within = errs.iter().filter(|&&e| e < 0.05).count() as f64 / errs.len() as f64;
    let matches = uf_metrics::matches::MatchCheck::from_errors(&pairs);
    Ok(Some(GtCheck { observations: errs.len(), median_abs_rel: errs[errs.len() / 2], within_5pct: within, matches }))
}

/// What `prepare --reference triangulate` reports (reference/prepare.json).
#[derive(Clone, Debug, serde::Serialize)]
pub struct TriangulationSummary {
    pub method: String,
    pub sweep_matches: usize,
    pub points_matched: usize,
    pub points_tracked: usize,
    pub median_reprojection_px: f64,
    /// Observations per training camera (by name).
    pub observations_per_view: std::collections::BTreeMap<String, usize>,
    /// Points per frame: minimum, median, maximum over the frames.
    pub points_per_frame: [usize; 3],
    /// Points seen by 2, 3, 4+ cameras.
    pub views_per_point: [usize; 3],
    pub gt: Option<GtCheck>,
}

impl TriangulationSummary {
    pub fn new(
        scene: &Scene,
        cams: &[usize],
        points: &[Point],
        stats: &crate::triangulate::Stats,
        cfg: &crate::triangulate::TriangulateConfig,
        gt: Option<GtCheck>,
    ) -> TriangulationSummary {
        let mut reproj: Vec<f64> = points.iter().map(|p| p.reproj).collect();
        reproj.sort_by(f64::total_cmp);
        let mut per_view: std::collections::BTreeMap<String, usize> = cams.iter().map(|&c| (scene.cameras[c].name.clone(), 0)).collect();
        let mut per_frame = vec![0usize; scene.frames()];
        let mut views = [0usize; 3];
        for p in points {
            for &(k, _) in &p.views {
                *per_view.get_mut(&scene.cameras[cams[k]].name).expect("a training camera") += 1;
            }
            if let Some(n) = per_frame.get_mut(p.frame) {
                *n += 1;
            }
            views[p.views.len().clamp(2, 4) - 2] += 1;
        }
        per_frame.sort_unstable();
        let pf = if per_frame.is_empty() { [0; 3] } else { [per_frame[0], per_frame[per_frame.len() / 2], per_frame[per_frame.len() - 1]] };
        TriangulationSummary {
            method: format!(
                "plane-sweep NCC, {}{}",
                if cfg.mutual_two_view { "3 views or 2 mutual" } else { "3 views" },
                if cfg.track_radius == 0 { "" } else { " + temporal tracks" }
            ),
            sweep_matches: stats.matches,
            points_matched: stats.triangulated,
            points_tracked: stats.temporal,
            median_reprojection_px: reproj.get(reproj.len() / 2).copied().unwrap_or(f64::NAN),
            observations_per_view: per_view,
            points_per_frame: pf,
            views_per_point: views,
            gt,
        }
    }
}

/// `prepare --reference triangulate`: triangulates the training cameras' images (corners
/// matched along epipolar lines, tracked through time), writes the maps, the points and
/// `reference/prepare.json`, and returns the summary (checked against ground truth when the
/// scene has it).
pub fn triangulated(scene: &Scene, train: &[usize], cfg: &crate::triangulate::TriangulateConfig) -> Result<TriangulationSummary> {
    use rayon::prelude::*;
    let images: Vec<Vec<crate::features::Grey>> = train
        .iter()
        .map(|&c| {
            (0..scene.frames())
                .into_par_iter()
                .map(|f| scene.image(c, f).map(|i| crate::features::Grey::from_rgb(&i)))
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    let cams: Vec<_> = train.iter().map(|&c| scene.cameras[c].clone()).collect();
    let (e, _) = uf_geom::scene_extent(&cams);
    let (points, stats) = crate::triangulate::reference_points(&cams, images, e, cfg);
    if points.is_empty() {
        return Err(Error::new(scene.root(), "triangulation found no points (try --reference <ply|colmap>)"));
    }
    let gt = check_against_gt(scene, train, &points)?;
    let summary = TriangulationSummary::new(scene, train, &points, &stats, cfg, gt);
    let maps = maps_from_tracks(scene, train, &points);
    write(scene, train, &maps, Some(&table(&points)))?;
    uf_io::atomic::write_json(&scene.layout.reference_summary(), &summary)?;
    Ok(summary)
}

/// What `prepare --reference <path>` imported.
#[derive(Clone, Debug)]
pub enum ImportSummary {
    /// A PLY or a COLMAP model: the point count and whether the points are per frame.
    Points { points: usize, per_frame: bool },
    /// MASt3R-SfM output (also written to `reference/prepare.json`).
    Mast3r(crate::mast3r::Mast3rSummary),
}

impl ImportSummary {
    /// The line `prepare` prints.
    pub fn line(&self, path: &Path) -> String {
        match self {
            ImportSummary::Points { points, per_frame } => {
                let kind = if *per_frame { "per frame" } else { "static, every frame" };
                format!("reference: {points} points ({kind}) from {}", path.display())
            }
            ImportSummary::Mast3r(s) => format!("reference: {}", serde_json::to_string(s).unwrap_or_default()),
        }
    }
}

/// `prepare --reference <path>`: the reference from MASt3R-SfM output (a folder with
/// `cameras.json`, or `frame_<NNNNN>/` runs), a COLMAP sparse model (any other folder) or a
/// PLY of points (x y z [confidence] [frame]). The one place that tells the three apart.
pub fn import(scene: &Scene, train: &[usize], path: &Path) -> Result<ImportSummary> {
    if uf_io::import::mast3r::is_mast3r(path) {
        return crate::mast3r::reference(scene, train, path, crate::mast3r::MIN_CONF).map(ImportSummary::Mast3r);
    }
    let (pos, conf, frames) = read_points(path, scene.frames())?;
    let maps = maps_from_cloud(scene, train, &pos, &conf, frames.as_deref());
    write(scene, train, &maps, Some(&points_table(&pos, conf, frames.as_deref())))?;
    Ok(ImportSummary::Points { points: pos.len(), per_frame: frames.is_some() })
}

/// The reference points as `reference/points.ply` holds them: x y z confidence [frame].
pub fn points_table(pos: &[DVec3], conf: Vec<f32>, frames: Option<&[usize]>) -> VertexTable {
    VertexTable {
        columns: vec![
            ("x".into(), pos.iter().map(|v| v.x as f32).collect()),
            ("y".into(), pos.iter().map(|v| v.y as f32).collect()),
            ("z".into(), pos.iter().map(|v| v.z as f32).collect()),
            ("confidence".into(), conf),
        ]
        .into_iter()
        .chain(frames.map(|f| ("frame".to_string(), f.iter().map(|&v| v as f32).collect())))
        .collect(),
        rgb: None,
    }
}
