//! Per-splat preprocessing (2DGS): the splat-to-screen homography T, the centre of the
//! projected ellipse (for the low-pass filter), a conservative screen bounding box, the
//! camera-facing normal and the view-dependent colour; and the backward pass from per-splat
//! gradients (dL/dT, dL/dcentre, dL/dopacity, dL/dcolour, dL/dnormal) to the parameters.

use crate::gaussians::Gaussians;
use crate::sh;
use uf_geom::Camera;

pub type M3 = [[f64; 3]; 3];
pub type V3 = [f64; 3];

/// Culling distance on the camera-space centre z (2DGS).
pub const NEAR: f64 = 0.2;
/// Cutoff radius (in splat sigmas) of the ellipse that gives the screen radius (3 sigma, 2DGS).
pub const CUTOFF: f64 = 3.0;
/// The low-pass filter is centred on the projected centre of the 1-sigma conic, as the 2DGS
/// CUDA rasteriser (`compute_aabb`, `temp_point {1, 1, -1}`) and gsplat's 2DGS do; under
/// perspective it differs from the 3-sigma ellipse's centre for oblique splats.
pub const FILTER_CONIC: f64 = 1.0;
/// Alpha below which a contribution is skipped.
pub const ALPHA_MIN: f64 = 1.0 / 255.0;

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn mv(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
fn mtv(m: &M3, v: V3) -> V3 {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}
pub(crate) fn vcross(a: V3, b: V3) -> V3 {
    cross(a, b)
}

/// Camera in the rasteriser's terms: A = K R_wc, b = K t_wc.
#[derive(Clone, Debug)]
pub struct RCam {
    pub width: usize,
    pub height: usize,
    pub a: M3,
    pub b: V3,
    pub r_wc: M3,
    pub t_wc: V3,
    pub center: V3,
}

impl RCam {
    pub fn new(c: &Camera) -> RCam {
        let w2c = c.world_to_camera();
        let r = [
            [w2c.x_axis.x, w2c.y_axis.x, w2c.z_axis.x],
            [w2c.x_axis.y, w2c.y_axis.y, w2c.z_axis.y],
            [w2c.x_axis.z, w2c.y_axis.z, w2c.z_axis.z],
        ];
        let t = [w2c.w_axis.x, w2c.w_axis.y, w2c.w_axis.z];
        let k = [[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]];
        let mut a = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] = (0..3).map(|q| k[i][q] * r[q][j]).sum();
            }
        }
        RCam { width: c.width, height: c.height, a, b: mv(&k, t), r_wc: r, t_wc: t, center: c.center().to_array() }
    }
}

/// Normalised quaternion and its norm (identity for a zero quaternion).
pub fn normalize_quat(q: [f64; 4]) -> ([f64; 4], f64) {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n > 1e-12) || !n.is_finite() {
        return ([1.0, 0.0, 0.0, 0.0], 0.0);
    }
    ([q[0] / n, q[1] / n, q[2] / n, q[3] / n], n)
}

/// Rotation matrix (rows) of a unit quaternion (w, x, y, z).
pub fn rotation(q: [f64; 4]) -> M3 {
    let [w, x, y, z] = q;
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// d(sum dR . R(q)) / dq for a unit quaternion.
fn rotation_backward(q: [f64; 4], dr: &M3) -> [f64; 4] {
    let [w, x, y, z] = q;
    let g = |m: M3| -> f64 { (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| m[i][j] * dr[i][j]).sum() };
    [
        g([[0.0, -2.0 * z, 2.0 * y], [2.0 * z, 0.0, -2.0 * x], [-2.0 * y, 2.0 * x, 0.0]]),
        g([[0.0, 2.0 * y, 2.0 * z], [2.0 * y, -4.0 * x, -2.0 * w], [2.0 * z, 2.0 * w, -4.0 * x]]),
        g([[-4.0 * y, 2.0 * x, 2.0 * w], [2.0 * x, 0.0, 2.0 * z], [-2.0 * w, 2.0 * z, -4.0 * y]]),
        g([[-4.0 * z, -2.0 * w, 2.0 * x], [2.0 * w, -4.0 * z, 2.0 * y], [2.0 * x, 2.0 * y, 0.0]]),
    ]
}

/// Projected splat.
#[derive(Clone, Debug, Default)]
pub struct Proj {
    /// Passed the near plane and has a finite ellipse centre (what a brute-force renderer uses).
    pub projectable: bool,
    /// Projectable, can reach alpha 1/255 and its box overlaps the image (what the tiles use).
    pub visible: bool,
    /// Rows of the homography: screen (x w, y w, w) = T (u, v, 1).
    pub t: M3,
    /// Centre of the projected 1-sigma conic (low-pass filter centre, 2DGS `point_image`).
    pub c2d: [f64; 2],
    /// Screen bounding box [x0, x1) x [y0, y1) in pixels where alpha can exceed 1/255.
    pub bbox: [usize; 4],
    /// Camera-space centre depth (sort key).
    pub depth: f64,
    pub alpha0: f64,
    /// rho beyond which alpha0 exp(-rho / 2) < 1/255 (skip without evaluating exp).
    pub rho_cut: f64,
    /// Screen radius in pixels: the larger half-extent of the projected 3-sigma ellipse (the
    /// `radii` 3DGS / 2DGS prune by screen size); 0 when that ellipse is not bounded.
    pub radius: f64,
    pub color: V3,
    pub normal: V3,
    /// Internal: whether each colour channel was clamped at 0, the normal flip sign.
    pub clamped: [bool; 3],
    pub flip: f64,
    /// -T22 / C22: how far T's third column (x T22) moves when the low-pass centre moves,
    /// per unit; the low-pass pixels' share of the centre gradient (AbsGS statistic).
    pub centre_share: f64,
}

/// Centre of the projected ellipse u^2 + v^2 <= c^2 and the dual-conic diagonal terms.
fn ellipse(t: &M3, c: f64) -> Option<([f64; 2], [f64; 2])> {
    let q = Conic::new(t, c);
    if q.c22.abs() < 1e-12 {
        return None;
    }
    let centre = [q.c02 / q.c22, q.c12 / q.c22];
    let half = [centre[0] * centre[0] - q.c00 / q.c22, centre[1] * centre[1] - q.c11 / q.c22];
    Some((centre, half))
}

/// The dual conic C = T diag(c^2, c^2, -1) T^T of a splat's ellipse at cutoff c (the entries
/// the centre and the box need), shared by `ellipse` and `project_backward`.
struct Conic {
    dg: [f64; 3],
    c00: f64,
    c11: f64,
    c02: f64,
    c12: f64,
    c22: f64,
}

impl Conic {
    fn new(t: &M3, c: f64) -> Conic {
        let dg = [c * c, c * c, -1.0];
        let cs = |a: usize, b: usize| (0..3).map(|k| t[a][k] * t[b][k] * dg[k]).sum::<f64>();
        Conic { dg, c00: cs(0, 0), c11: cs(1, 1), c02: cs(0, 2), c12: cs(1, 2), c22: cs(2, 2) }
    }
}

/// Forward preprocessing of splat i.
pub fn project(g: &Gaussians, i: usize, cam: &RCam) -> Proj {
    let mean = g.mean[i];
    let pc = [dot(cam.r_wc[0], mean) + cam.t_wc[0], dot(cam.r_wc[1], mean) + cam.t_wc[1], dot(cam.r_wc[2], mean) + cam.t_wc[2]];
    let mut p = Proj { depth: pc[2], ..Default::default() };
    if !(pc[2] > NEAR) {
        return p;
    }
    let (q, _) = normalize_quat(g.quat[i]);
    let r = rotation(q);
    let s = [g.log_scale[i][0].clamp(-30.0, 30.0).exp(), g.log_scale[i][1].clamp(-30.0, 30.0).exp()];
    let tu = [r[0][0] * s[0], r[1][0] * s[0], r[2][0] * s[0]];
    let tv = [r[0][1] * s[1], r[1][1] * s[1], r[2][1] * s[1]];
    let (au, av) = (mv(&cam.a, tu), mv(&cam.a, tv));
    let am = mv(&cam.a, mean);
    let ac = [am[0] + cam.b[0], am[1] + cam.b[1], am[2] + cam.b[2]];
    p.t = [[au[0], av[0], ac[0]], [au[1], av[1], ac[1]], [au[2], av[2], ac[2]]];
    let Some((c2d, _)) = ellipse(&p.t, FILTER_CONIC) else { return p };
    if !(c2d[0].is_finite() && c2d[1].is_finite()) {
        return p;
    }
    p.c2d = c2d;
    p.centre_share = -p.t[2][2] / Conic::new(&p.t, FILTER_CONIC).c22;
    let half3 = ellipse(&p.t, CUTOFF).map_or([-1.0; 2], |e| e.1);
    if half3[0] >= 0.0 && half3[1] >= 0.0 && p.t[2][2] - CUTOFF * p.t[2][0].hypot(p.t[2][1]) > 1e-9 {
        p.radius = half3[0].max(half3[1]).sqrt();
    }
    let op = g.opacity[i].clamp(-60.0, 60.0);
    p.alpha0 = 1.0 / (1.0 + (-op).exp());
    p.projectable = true;
    if p.alpha0 < ALPHA_MIN {
        return p;
    }
    // Conservative box: where rho <= rho_max with alpha0 exp(-rho/2) >= 1/255, from the splat
    // ellipse at that cutoff (when the disc lies wholly in front of the camera) and the
    // low-pass disc around c2d; otherwise the whole image.
    let rho_max = 2.0 * (p.alpha0 / ALPHA_MIN).ln();
    p.rho_cut = rho_max;
    let cut = rho_max.sqrt();
    let (w, h) = (cam.width as f64, cam.height as f64);
    let in_front = p.t[2][2] - cut * (p.t[2][0].hypot(p.t[2][1])) > 1e-9;
    let lp = (rho_max / 2.0).sqrt();
    let mut bx = [c2d[0] - lp, c2d[0] + lp, c2d[1] - lp, c2d[1] + lp];
    match (in_front, ellipse(&p.t, cut)) {
        (true, Some((c, half))) if half[0] >= 0.0 && half[1] >= 0.0 => {
            let e = [half[0].sqrt(), half[1].sqrt()];
            bx = [bx[0].min(c[0] - e[0]), bx[1].max(c[0] + e[0]), bx[2].min(c[1] - e[1]), bx[3].max(c[1] + e[1])];
        }
        _ => bx = [0.0, w, 0.0, h],
    }
    let clampx = |v: f64, hi: f64| v.clamp(0.0, hi) as usize;
    p.bbox = [clampx(bx[0].floor(), w), clampx(bx[1].floor() + 1.0, w), clampx(bx[2].floor(), h), clampx(bx[3].floor() + 1.0, h)];
    if p.bbox[0] >= p.bbox[1] || p.bbox[2] >= p.bbox[3] {
        return p;
    }
    p.visible = true;
    // Normal facing the camera (only splats that can be seen need it and the colour).
    let n = [r[0][2], r[1][2], r[2][2]];
    p.flip = if dot(n, sub(mean, cam.center)) > 0.0 { -1.0 } else { 1.0 };
    p.normal = scale(n, p.flip);
    // Colour: max(0.5 + SH(dir), 0).
    let dv = sub(mean, cam.center);
    let dl = dot(dv, dv).sqrt().max(1e-12);
    let b = sh::values(scale(dv, 1.0 / dl), g.sh_degree);
    for ch in 0..3 {
        let v: f64 = 0.5 + (0..sh::coeffs(g.sh_degree)).map(|k| b[k] * g.sh[i][k][ch]).sum::<f64>();
        p.clamped[ch] = v < 0.0;
        p.color[ch] = v.max(0.0);
    }
    p
}

/// Per-splat gradients gathered by the rasteriser backward.
#[derive(Clone, Copy, Debug, Default)]
pub struct ProjGrad {
    pub t: M3,
    pub c2d: [f64; 2],
    pub alpha0: f64,
    /// rho beyond which alpha0 exp(-rho / 2) < 1/255 (skip without evaluating exp).
    pub rho_cut: f64,
    pub color: V3,
    pub normal: V3,
    /// Sum over pixels of |dL_pixel / dT02|, |dL_pixel / dT12| (the low-pass pixels' part
    /// mapped through `Proj::centre_share`): AbsGS's statistic, before the T22 factor.
    pub centre_abs: [f64; 2],
}

impl ProjGrad {
    pub fn add(&mut self, o: &ProjGrad) {
        for r in 0..3 {
            for c in 0..3 {
                self.t[r][c] += o.t[r][c];
            }
            self.color[r] += o.color[r];
            self.normal[r] += o.normal[r];
        }
        self.c2d[0] += o.c2d[0];
        self.c2d[1] += o.c2d[1];
        self.alpha0 += o.alpha0;
        self.centre_abs[0] += o.centre_abs[0];
        self.centre_abs[1] += o.centre_abs[1];
    }
}

/// Parameter gradients of one splat.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ParamGrad {
    pub mean: V3,
    pub quat: [f64; 4],
    pub log_scale: [f64; 2],
    pub opacity: f64,
    pub sh: [[f64; 3]; 16],
    /// Not a parameter: dL / d(projected centre) in pixels, the change of the loss when the
    /// splat's centre moves one pixel on screen at fixed depth (T's third column moved by
    /// (dx, dy) * T22, low-pass centre included). The densification statistic of 3DGS / 2DGS
    /// (2DGS computes it as dL/dT02 * T22 in `preprocessCUDA`, then scales to NDC by W/2, H/2).
    pub mean2d: [f64; 2],
    /// Not a parameter: the sum over pixels of |each pixel's part of `mean2d`| (AbsGS,
    /// gsplat's `absgrad`): large where pixel gradients cancel, as under a splat that blurs
    /// detail. At least |mean2d| component-wise.
    pub mean2d_abs: [f64; 2],
}

/// Backward of `project` for splat i.
pub fn project_backward(g: &Gaussians, i: usize, cam: &RCam, p: &Proj, dp: &ProjGrad) -> ParamGrad {
    let mut out = ParamGrad::default();
    // A splat no tile saw has no gradient.
    if !p.visible {
        return out;
    }
    let mean = g.mean[i];
    let mut dt = dp.t;
    // Ellipse centre c = (C02 / C22, C12 / C22), C = T diag(c^2, c^2, -1) T^T.
    let Conic { dg, c02, c12, c22, .. } = Conic::new(&p.t, FILTER_CONIC);
    let (d02, d12) = (dp.c2d[0] / c22, dp.c2d[1] / c22);
    let d22 = -(dp.c2d[0] * c02 + dp.c2d[1] * c12) / (c22 * c22);
    for k in 0..3 {
        dt[0][k] += d02 * p.t[2][k] * dg[k];
        dt[2][k] += d02 * p.t[0][k] * dg[k];
        dt[1][k] += d12 * p.t[2][k] * dg[k];
        dt[2][k] += d12 * p.t[1][k] * dg[k];
        dt[2][k] += 2.0 * d22 * p.t[2][k] * dg[k];
    }
    out.mean2d = [dt[0][2] * p.t[2][2], dt[1][2] * p.t[2][2]];
    out.mean2d_abs = [dp.centre_abs[0] * p.t[2][2].abs(), dp.centre_abs[1] * p.t[2][2].abs()];
    // T columns: A t_u, A t_v, A mean + b.
    let col = |c: usize| [dt[0][c], dt[1][c], dt[2][c]];
    let dtu = mtv(&cam.a, col(0));
    let dtv = mtv(&cam.a, col(1));
    let mut dmean = mtv(&cam.a, col(2));
    let (q, qn) = normalize_quat(g.quat[i]);
    let r = rotation(q);
    let s = [g.log_scale[i][0].clamp(-30.0, 30.0).exp(), g.log_scale[i][1].clamp(-30.0, 30.0).exp()];
    let ru = [r[0][0], r[1][0], r[2][0]];
    let rv = [r[0][1], r[1][1], r[2][1]];
    if g.log_scale[i][0].abs() < 30.0 {
        out.log_scale[0] = s[0] * dot(ru, dtu);
    }
    if g.log_scale[i][1].abs() < 30.0 {
        out.log_scale[1] = s[1] * dot(rv, dtv);
    }
    let mut dr = [[0.0; 3]; 3];
    for k in 0..3 {
        dr[k][0] = s[0] * dtu[k];
        dr[k][1] = s[1] * dtv[k];
        dr[k][2] = p.flip * dp.normal[k];
    }
    if qn > 0.0 {
        let dq = rotation_backward(q, &dr);
        let qd: f64 = (0..4).map(|k| q[k] * dq[k]).sum();
        for k in 0..4 {
            out.quat[k] = (dq[k] - q[k] * qd) / qn;
        }
    }
    let op = g.opacity[i];
    if op.abs() < 60.0 {
        out.opacity = dp.alpha0 * p.alpha0 * (1.0 - p.alpha0);
    }
    // Colour through SH and the view direction.
    let dv = sub(mean, cam.center);
    let dl = dot(dv, dv).sqrt().max(1e-12);
    let dir = scale(dv, 1.0 / dl);
    let (b, gb) = sh::basis(dir, g.sh_degree);
    let mut ddir = [0.0; 3];
    for ch in 0..3 {
        if p.clamped[ch] {
            continue;
        }
        let dc = dp.color[ch];
        for k in 0..sh::coeffs(g.sh_degree) {
            out.sh[k][ch] = b[k] * dc;
            for a in 0..3 {
                ddir[a] += g.sh[i][k][ch] * dc * gb[k][a];
            }
        }
    }
    let proj = dot(dir, ddir);
    for a in 0..3 {
        dmean[a] += (ddir[a] - dir[a] * proj) / dl;
    }
    out.mean = dmean;
    out
}
