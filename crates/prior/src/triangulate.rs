//! Reference geometry from known cameras (no learned matcher). At ~90° baselines raw patches do
//! not correlate (measured on synth scenes: median NCC 0.19 at the true match), so each corner
//! is matched by a plane sweep along its ray: the patch is warped into the other camera through
//! a small set of plane orientations (up, facing either camera, their bisector) and scored by
//! NCC; a clear single peak is required and a third camera must confirm, or the match must be
//! mutual (swept back, it returns to its corner) where no third camera sees it. Matches are then
//! followed through time within each camera (local NCC search against the first patch), so one
//! match yields a 4-D track. Every observation set is triangulated by least squares over rays.

use crate::features::{self, Grey};
use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;
use uf_geom::Camera;

/// Thresholds (defaults chosen on synth scenes; see docs/BENCHMARKS.md).
#[derive(Clone, Debug)]
pub struct TriangulateConfig {
    /// Corners per image (strongest first).
    pub corners: usize,
    /// Also seed every `grid`-th pixel with enough patch contrast: textured surfaces without
    /// strong corners (walls) then get points too. 0 = the spacing that gives about
    /// `grid_seeds` seeds per image (`spacing`).
    pub grid: usize,
    /// Grid seeds per image when `grid` is 0 (0 = corners only). On the synth suite's small
    /// scenes (128x96, spacing 4) the denser reference lowers the aligned depth's AbsRel on
    /// all 15 (0-28 %; one of 11 other seeds' scenes is worse) (docs/BENCHMARKS.md,
    /// session 26), for ~8x the triangulation's time.
    pub grid_seeds: usize,
    /// Minimum NCC of a plane-swept cross-view match.
    pub min_ncc: f32,
    /// Best NCC minus the best peak elsewhere along the ray (more than 4 depth samples away).
    pub margin: f32,
    /// Maximum reprojection error of a triangulated point, pixels.
    pub max_reproj_px: f64,
    /// Minimum angle between the rays, degrees.
    pub min_angle_deg: f64,
    /// Depth range searched along a ray, in units of the scene extent E.
    pub near_far: (f64, f64),
    /// Follow matches through time (0 disables); search radius in pixels per frame.
    pub track_radius: usize,
    /// Minimum NCC between a tracked patch and its first appearance.
    pub track_ncc: f32,
    /// Views a point needs: 2 keeps every two-view match; 3 asks a third camera to confirm
    /// (repetitive texture defeats two-view matching at wide baselines).
    pub min_views: usize,
    /// NCC a third view's patch needs (against either matched patch) to confirm.
    pub support_ncc: f32,
    /// Also keep a two-view match that no third camera sees when it is mutual: the matched
    /// pixel, swept back into the first camera, lands within `max_reproj_px` of the corner
    /// it came from (the left-right check of stereo matching). At ~90 degrees most surfaces
    /// are seen by two of four cameras only. On by default: on three synth seeds it keeps the
    /// accuracy (share within 5 % of GT depth 0.93 / 0.96 / 0.73 either way) with 5 % more
    /// observations; on the Panoptic capture it finds 2.8x the matches (docs/BENCHMARKS.md).
    pub mutual_two_view: bool,
}

impl TriangulateConfig {
    /// The grid seeds' spacing in a `w` x `h` image (0 = no grid seeds).
    pub fn spacing(&self, w: usize, h: usize) -> usize {
        match (self.grid, self.grid_seeds) {
            (0, 0) => 0,
            (0, n) => (((w * h) as f64 / n as f64).sqrt().round() as usize).max(2),
            (g, _) => g,
        }
    }
}

impl Default for TriangulateConfig {
    fn default() -> Self {
        TriangulateConfig {
            corners: 1500,
            grid: 0,
            grid_seeds: 768,
            min_ncc: 0.85,
            margin: 0.05,
            max_reproj_px: 1.5,
            min_angle_deg: 3.0,
            near_far: (0.05, 4.0),
            track_radius: 6,
            track_ncc: 0.85,
            min_views: 3,
            support_ncc: 0.75,
            mutual_two_view: true,
        }
    }
}

/// One triangulated point at one frame.
#[derive(Clone, Debug)]
pub struct Point {
    pub frame: usize,
    pub pos: DVec3,
    /// Observations: (camera index into the camera list given, pixel).
    pub views: Vec<(usize, DVec2)>,
    /// Mean reprojection error, pixels.
    pub reproj: f64,
    /// In [0, 1]: match NCC x parallax factor x reprojection factor.
    pub conf: f32,
    /// Track id shared by the same physical point over time.
    pub track: u32,
    /// True when found by following a track rather than by matching at this frame.
    pub temporal: bool,
}

/// Least-squares intersection of rays (minimises the sum of squared distances to the lines).
pub fn intersect(rays: &[(DVec3, DVec3)]) -> Option<DVec3> {
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for (o, d) in rays {
        let d = d.normalize();
        let m = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * *o;
    }
    (a.determinant().abs() > 1e-12).then(|| a.inverse() * b)
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Triangulates pixel observations; None when behind a camera, badly reprojected or too flat.
pub fn triangulate(cams: &[Camera], views: &[(usize, DVec2)], cfg: &TriangulateConfig) -> Option<(DVec3, f64, f64)> {
    let rays: Vec<(DVec3, DVec3)> = views.iter().map(|(c, uv)| cams[*c].ray(*uv)).collect();
    let p = intersect(&rays)?;
    let mut err = 0.0;
    for (c, uv) in views {
        let (q, _) = cams[*c].project(p)?;
        let e = (q - *uv).length();
        if e > cfg.max_reproj_px {
            return None;
        }
        err += e;
    }
    let mut max_angle: f64 = 0.0;
    for i in 0..rays.len() {
        for j in i + 1..rays.len() {
            max_angle = max_angle.max(angle_deg(p - rays[i].0, p - rays[j].0));
        }
    }
    (max_angle >= cfg.min_angle_deg).then_some((p, err / views.len() as f64, max_angle))
}

struct Image {
    grey: Grey,
    corners: Vec<(usize, usize)>,
    desc: Vec<Vec<f32>>,
}

fn prepare(grey: Grey, n: usize, grid: usize) -> Image {
    let mut corners = Vec::new();
    let mut desc = Vec::new();
    let mut seeds = features::corners(&grey, n);
    if grid > 0 {
        let taken: std::collections::HashSet<(usize, usize)> = seeds.iter().map(|&(x, y)| (x / grid, y / grid)).collect();
        for y in (grid / 2..grey.h).step_by(grid) {
            for x in (grid / 2..grey.w).step_by(grid) {
                if !taken.contains(&(x / grid, y / grid)) {
                    seeds.push((x, y));
                }
            }
        }
    }
    for (x, y) in seeds {
        if let Some(d) = features::descriptor(&grey, x, y) {
            corners.push((x, y));
            desc.push(d);
        }
    }
    Image { grey, corners, desc }
}

fn centre(p: (usize, usize)) -> DVec2 {
    DVec2::new(p.0 as f64 + 0.5, p.1 as f64 + 0.5)
}

/// Samples of a patch of camera `ci` around integer pixel `p`, lifted onto the plane through
/// `x0` with normal `n` and read bilinearly in `gj` through camera `cj`; zero-mean unit-norm.
/// `shift` moves the sampling positions in camera j (to locate the best-aligned observation).
fn warped_patch(ci: &Camera, p: (usize, usize), x0: DVec3, n: DVec3, cj: &Camera, gj: &Grey, shift: DVec2) -> Option<Vec<f32>> {
    let r = features::R as i64;
    let mut v = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    for dy in -r..=r {
        for dx in -r..=r {
            let uv = DVec2::new(p.0 as f64 + 0.5 + dx as f64, p.1 as f64 + 0.5 + dy as f64);
            let (o, d) = ci.ray(uv);
            let den = n.dot(d);
            if den.abs() < 1e-6 {
                return None;
            }
            let t = n.dot(x0 - o) / den;
            if t <= 0.0 {
                return None;
            }
            let (q, _) = cj.project(o + d * t)?;
            let q = q + shift;
            let b = uf_geom::sampling::Bilinear::at(q.x, q.y, gj.w, gj.h)?;
            v.push((0..4).map(|k| b.w[k] as f32 * gj.v[b.idx[k]]).sum::<f32>());
        }
    }
    features::normalise(v, 1e-4)
}

/// Candidate plane normals at a point seen from camera centres `oi`, `oj`.
fn normals(x: DVec3, oi: DVec3, oj: DVec3, up: DVec3) -> [DVec3; 4] {
    let (a, b) = ((oi - x).normalize(), (oj - x).normalize());
    [up, a, b, (a + b).normalize_or(up)]
}

/// Depth samples along a ray.
const SWEEP: usize = 96;

/// Plane sweep of corner `k` of `a` (camera `ci`) into camera `cj`: (point, ncc, normal) at the
/// best depth, when it beats `min_ncc` and every peak farther than 4 samples by `margin`.
fn sweep(
    p: (usize, usize),
    d: &[f32],
    ci: &Camera,
    cj: &Camera,
    gj: &Grey,
    range: (f64, f64),
    up: DVec3,
    cfg: &TriangulateConfig,
) -> Option<(DVec3, f32, DVec3)> {
    let (o, dir) = ci.ray(centre(p));
    let mut scores = vec![(-1f32, DVec3::ZERO, DVec3::ZERO); SWEEP];
    for (s, slot) in scores.iter_mut().enumerate() {
        let t = range.0 * (range.1 / range.0).powf(s as f64 / (SWEEP - 1) as f64);
        let x = o + dir * t;
        if cj.project(x).is_none_or(|(q, _)| !cj.contains(q)) {
            continue;
        }
        for n in normals(x, o, cj.center(), up) {
            if let Some(w) = warped_patch(ci, p, x, n, cj, gj, DVec2::ZERO) {
                let c = features::ncc(d, &w);
                if c > slot.0 {
                    *slot = (c, x, n);
                }
            }
        }
    }
    let (best, &(c, x, n)) = scores.iter().enumerate().max_by(|a, b| a.1 .0.total_cmp(&b.1 .0))?;
    let rival = scores.iter().enumerate().filter(|(s, _)| s.abs_diff(best) > 4).map(|(_, v)| v.0).fold(-1f32, f32::max);
    (c >= cfg.min_ncc && c - rival >= cfg.margin).then_some((x, c, n))
}

/// Counts of what each stage produced, for reports.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Stats {
    pub matches: usize,
    pub triangulated: usize,
    pub temporal: usize,
}

/// Triangulates reference points for every frame. `images[c][f]` are the training cameras'
/// images (`cams[c]`), `extent` the scene extent E (sets the epipolar depth range).
pub fn reference_points(cams: &[Camera], images: Vec<Vec<Grey>>, extent: f64, cfg: &TriangulateConfig) -> (Vec<Point>, Stats) {
    let frames = images.first().map_or(0, |v| v.len());
    let range = (cfg.near_far.0 * extent, cfg.near_far.1 * extent);
    let prepared: Vec<Vec<Image>> = images
        .into_iter()
        .map(|v| {
            v.into_par_iter()
                .map(|g| {
                    let grid = cfg.spacing(g.w, g.h);
                    prepare(g, cfg.corners, grid)
                })
                .collect()
        })
        .collect();
    let pairs: Vec<(usize, usize, usize)> =
        (0..frames).flat_map(|f| (0..cams.len()).flat_map(move |i| (i + 1..cams.len()).map(move |j| (f, i, j)))).collect();
    // World up from the cameras (OpenCV: image y points down), for the floor-like planes.
    let up = (-cams.iter().map(|c| c.rotation().col(1)).sum::<DVec3>()).normalize_or(DVec3::Y);
    // 1. Plane-sweep matches of every corner of camera i into every other camera j.
    let candidates: Vec<(usize, usize, usize, usize)> = pairs
        .iter()
        .flat_map(|&(f, i, j)| [(f, i, j), (f, j, i)])
        .flat_map(|(f, i, j)| (0..prepared[i][f].corners.len()).map(move |k| (f, i, j, k)))
        .collect();
    let found: Vec<Option<(usize, usize, usize, usize, DVec3, f32, DVec3)>> = candidates
        .par_iter()
        .map(|&(f, i, j, k)| {
            let a = &prepared[i][f];
            sweep(a.corners[k], &a.desc[k], &cams[i], &cams[j], &prepared[j][f].grey, range, up, cfg).map(|(x, c, n)| (f, i, j, k, x, c, n))
        })
        .collect();
    let mut stats = Stats { matches: found.iter().flatten().count(), ..Stats::default() };
    // 2. Confirm in a third view, triangulate; remember which pixels they occupy.
    let mut points = Vec::new();
    let mut seeds = Vec::new();
    let mut occupied = std::collections::HashSet::new();
    for &(f, i, j, k, x, c, n) in found.iter().flatten() {
        let pa = prepared[i][f].corners[k];
        let Some((qb, _)) = refine(&cams[i], pa, &prepared[i][f].desc[k], x, n, &cams[j], &prepared[j][f].grey) else { continue };
        let pb = (qb.x as usize, qb.y as usize);
        let mut views = vec![(i, centre(pa)), (j, qb)];
        views.extend(support(cams, &prepared, f, i, pa, &prepared[i][f].desc[k], x, n, (i, j), cfg));
        if views.len() < cfg.min_views {
            // Two views only: kept when the match is mutual (swept back from camera j it lands
            // on the corner it came from).
            let mutual = cfg.mutual_two_view
                && features::descriptor(&prepared[j][f].grey, pb.0, pb.1)
                    .and_then(|db| sweep(pb, &db, &cams[j], &cams[i], &prepared[i][f].grey, range, up, cfg))
                    .and_then(|(xb, _, _)| cams[i].project(xb))
                    .is_some_and(|(q, _)| (q - centre(pa)).length() <= cfg.max_reproj_px);
            if !(mutual && views.len() == 2) {
                continue;
            }
        }
        let Some((pos, reproj, angle)) = triangulate(cams, &views, cfg) else { continue };
        if !occupied.insert((f, i, pa)) {
            continue;
        }
        let track = points.len() as u32;
        occupied.insert((f, j, pb));
        points.push(Point { frame: f, pos, views, reproj, conf: confidence(c, angle, reproj, cfg), track, temporal: false });
        let db = features::descriptor(&prepared[j][f].grey, pb.0, pb.1);
        if let Some(db) = db {
            seeds.push((f, (i, pa, prepared[i][f].desc[k].clone()), (j, pb, db), track));
        }
    }
    stats.triangulated = points.len();
    // 3. Follow each through time until the patch is lost or reaches a pixel another match
    //    already holds (that match's own track carries on from there).
    if cfg.track_radius > 0 {
        let followed: Vec<Vec<Point>> = seeds
            .par_iter()
            .map(|(f, (i, pa, da), (j, pb, db), track)| {
                let (f, track) = (*f, *track);
                let a = (*i, (*pa, da.as_slice()));
                let b = (*j, (*pb, db.as_slice()));
                let mut out = Vec::new();
                follow(cams, &prepared, a, b, f, track, cfg, &occupied, &mut out);
                out
            })
            .collect();
        let mut seen = std::collections::HashSet::new();
        for p in followed.into_iter().flatten() {
            let key = (p.frame, p.views[0].0, (p.views[0].1.x as i64, p.views[0].1.y as i64));
            if seen.insert(key) {
                points.push(p);
            }
        }
        stats.temporal = points.len() - stats.triangulated;
    }
    (points, stats)
}

/// Best-correlating observation within ±2 px of the plane-predicted one in camera j: the
/// position and its NCC. The NCC is sampled on a 0.5 px grid and the peak refined to sub-pixel
/// by a parabola through it and its neighbours along each axis. Without it every observation
/// would sit exactly on the swept point and the reprojection error would say nothing.
fn refine(ci: &Camera, pa: (usize, usize), d: &[f32], x: DVec3, n: DVec3, cj: &Camera, gj: &Grey) -> Option<(DVec2, f32)> {
    const R: i32 = 4;
    const STEP: f64 = 0.5;
    let (uv, _) = cj.project(x)?;
    // The patch is read at positions shifted by s, so texture found there sits at uv + s.
    let side = (2 * R + 1) as usize;
    let mut grid = vec![f32::NEG_INFINITY; side * side];
    let mut best: Option<(i32, i32, f32)> = None;
    for sy in -R..=R {
        for sx in -R..=R {
            let s = DVec2::new(sx as f64, sy as f64) * STEP;
            if let Some(w) = warped_patch(ci, pa, x, n, cj, gj, s) {
                let c = features::ncc(d, &w);
                grid[((sy + R) as usize) * side + (sx + R) as usize] = c;
                if best.is_none_or(|b| c > b.2) {
                    best = Some((sx, sy, c));
                }
            }
        }
    }
    let (bx, by, c) = best?;
    let at = |x: i32, y: i32| -> Option<f64> {
        ((-R..=R).contains(&x) && (-R..=R).contains(&y))
            .then(|| grid[((y + R) as usize) * side + (x + R) as usize] as f64)
            .filter(|v| v.is_finite())
    };
    // Vertex of the parabola through (-1, l), (0, m), (1, r): (l - r) / (2 (l - 2m + r)), in
    // (-0.5, 0.5) at a strict maximum; none at the grid's edge or on a flat peak.
    let vertex = |l: Option<f64>, m: f64, r: Option<f64>| -> f64 {
        match (l, r) {
            (Some(l), Some(r)) if l - 2.0 * m + r < -1e-9 => ((l - r) / (2.0 * (l - 2.0 * m + r))).clamp(-0.5, 0.5),
            _ => 0.0,
        }
    };
    let m = c as f64;
    let ox = vertex(at(bx - 1, by), m, at(bx + 1, by));
    let oy = vertex(at(bx, by - 1), m, at(bx, by + 1));
    Some((uv + DVec2::new(bx as f64 + ox, by as f64 + oy) * STEP, c))
}

/// Other training cameras that see the point (in front, inside the image) and whose image,
/// read through the matched plane, correlates with the seed patch.
#[allow(clippy::too_many_arguments)]
fn support(
    cams: &[Camera],
    imgs: &[Vec<Image>],
    f: usize,
    i: usize,
    pa: (usize, usize),
    d: &[f32],
    x: DVec3,
    n: DVec3,
    pair: (usize, usize),
    cfg: &TriangulateConfig,
) -> Vec<(usize, DVec2)> {
    let mut out = Vec::new();
    for (k, cam) in cams.iter().enumerate() {
        if k == pair.0 || k == pair.1 {
            continue;
        }
        let Some((uv, _)) = cam.project(x) else { continue };
        if !cam.contains(uv) || n.dot(cam.center() - x) <= 0.0 {
            continue;
        }
        if let Some((uv, c)) = refine(&cams[i], pa, d, x, n, cam, &imgs[k][f].grey) {
            if c >= cfg.support_ncc {
                out.push((k, uv));
            }
        }
    }
    out
}

fn confidence(ncc: f32, angle: f64, reproj: f64, cfg: &TriangulateConfig) -> f32 {
    let parallax = (angle / 15.0).min(1.0);
    let fit = 1.0 - 0.5 * reproj / cfg.max_reproj_px;
    (ncc.clamp(0.0, 1.0) as f64 * parallax * fit).clamp(0.0, 1.0) as f32
}

type Obs<'a> = (usize, ((usize, usize), &'a [f32]));

/// Follows a two-view match forwards and backwards in time within both cameras, re-triangulating
/// at each frame until either patch is lost.
#[allow(clippy::too_many_arguments)]
fn follow(
    cams: &[Camera],
    imgs: &[Vec<Image>],
    a: Obs,
    b: Obs,
    f0: usize,
    track: u32,
    cfg: &TriangulateConfig,
    occupied: &std::collections::HashSet<(usize, usize, (usize, usize))>,
    out: &mut Vec<Point>,
) {
    let frames = imgs[a.0].len();
    for dir in [1i64, -1] {
        let (mut pa, mut pb) = (a.1 .0, b.1 .0);
        let mut f = f0 as i64 + dir;
        while f >= 0 && (f as usize) < frames {
            let fu = f as usize;
            let step = |cam: usize, p: (usize, usize), d: &[f32]| {
                features::search(&imgs[cam][fu].grey, d, p.0, p.1, cfg.track_radius).filter(|r| r.2 >= cfg.track_ncc)
            };
            let (Some(na), Some(nb)) = (step(a.0, pa, a.1 .1), step(b.0, pb, b.1 .1)) else { break };
            pa = (na.0, na.1);
            pb = (nb.0, nb.1);
            if occupied.contains(&(fu, a.0, pa)) || occupied.contains(&(fu, b.0, pb)) {
                break;
            }
            let views = vec![(a.0, centre(pa)), (b.0, centre(pb))];
            let Some((pos, reproj, angle)) = triangulate(cams, &views, cfg) else { break };
            let conf = confidence(na.2.min(nb.2), angle, reproj, cfg);
            out.push(Point { frame: fu, pos, views, reproj, conf, track, temporal: true });
            f += dir;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_through_a_point_intersect_there() {
        let p = DVec3::new(0.3, -0.2, 2.0);
        let rays: Vec<_> =
            [DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.5), DVec3::new(-1.0, 1.0, 0.0)].iter().map(|&o| (o, p - o)).collect();
        assert!((intersect(&rays).unwrap() - p).length() < 1e-9);
        // Parallel rays have no intersection.
        assert!(intersect(&[(DVec3::ZERO, DVec3::Z), (DVec3::X, DVec3::Z)]).is_none());
    }

    #[test]
    fn grid_spacing_gives_about_the_seed_count_asked_for() {
        let auto = TriangulateConfig::default();
        // 128 x 96 / 768 = 16 pixels per seed: every 4th pixel each way.
        assert_eq!(auto.spacing(128, 96), 4);
        // 320 x 180 / 768 = 75 pixels per seed: 8.66, every 9th.
        assert_eq!(auto.spacing(320, 180), 9);
        for (w, h) in [(128, 96), (160, 120), (320, 180), (512, 288), (1920, 1080)] {
            let g = auto.spacing(w, h);
            let seeds = (w / g) * (h / g);
            assert!((0.6..1.5).contains(&(seeds as f64 / 768.0)), "{w}x{h}: spacing {g}, {seeds} seeds");
        }
        // Tiny images still step by at least 2; an explicit spacing wins; both zero: corners only.
        assert_eq!(auto.spacing(8, 8), 2);
        assert_eq!(TriangulateConfig { grid: 6, ..Default::default() }.spacing(128, 96), 6);
        assert_eq!(TriangulateConfig { grid_seeds: 0, ..Default::default() }.spacing(128, 96), 0);
    }
}
