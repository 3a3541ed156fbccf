//! Scenes and cameras the rasteriser tests share.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use uf_geom::{Camera, DVec2, DVec3, Split};
use uf_splat::project::{normalize_quat, project, rotation, RCam, ALPHA_MIN, NEAR};
use uf_splat::Gaussians;

pub fn cam(w: usize, h: usize) -> Camera {
    Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.3, -4.0, 1.2), DVec3::new(0.0, 0.0, 0.3), DVec3::Z)
}

pub fn random_scene(n: usize, seed: u64, degree: usize, spread: f64) -> Gaussians {
    let mut r = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut g = Gaussians { sh_degree: degree, ..Default::default() };
    for _ in 0..n {
        g.push(
            [r.gen_range(-spread..spread), r.gen_range(-spread..spread), r.gen_range(-spread..spread) + 0.3],
            [r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0)],
            [r.gen_range(-2.0..-0.5), r.gen_range(-2.0..-0.5)],
            r.gen_range(-1.0..2.0),
            [r.gen(), r.gen(), r.gen()],
        );
        let last = g.sh.len() - 1;
        for k in 1..16 {
            for c in 0..3 {
                g.sh[last][k][c] = if k < (degree + 1) * (degree + 1) { r.gen_range(-0.3..0.3) } else { 0.0 };
            }
        }
    }
    g
}

/// The output maps of the brute-force renderer.
pub struct Maps {
    pub rgb: Vec<f64>,
    pub alpha: Vec<f64>,
    pub depth_sum: Vec<f64>,
    pub median: Vec<f64>,
    pub normal_sum: Vec<f64>,
    pub distortion: Vec<f64>,
}

/// Independent per-pixel renderer: world-space ray / splat-plane intersection, global depth
/// order, no tiles, no bounding boxes.
pub fn brute(g: &Gaussians, c: &Camera, bg: [f64; 3]) -> Maps {
    let rc = RCam::new(c);
    let (w, h) = (c.width, c.height);
    let proj: Vec<_> = (0..g.len()).map(|i| project(g, i, &rc)).collect();
    let mut order: Vec<usize> = (0..g.len()).filter(|&i| proj[i].projectable && proj[i].alpha0 >= ALPHA_MIN).collect();
    order.sort_by(|&a, &b| proj[a].depth.total_cmp(&proj[b].depth).then(a.cmp(&b)));
    let mut out = Maps {
        rgb: vec![0.0; 3 * w * h],
        alpha: vec![0.0; w * h],
        depth_sum: vec![0.0; w * h],
        median: vec![0.0; w * h],
        normal_sum: vec![0.0; 3 * w * h],
        distortion: vec![0.0; w * h],
    };
    for py in 0..h {
        for px in 0..w {
            let i = py * w + px;
            let (o, d) = c.ray(DVec2::new(px as f64 + 0.5, py as f64 + 0.5));
            let (mut t, mut acc, mut s1, mut s2) = (1.0, [0.0; 8], 0.0, 0.0);
            for &s in &order {
                let p = &proj[s];
                let (q, _) = normalize_quat(g.quat[s]);
                let r = rotation(q);
                let col = |k: usize| DVec3::new(r[0][k], r[1][k], r[2][k]);
                let mu = DVec3::from_array(g.mean[s]);
                let n = col(2);
                let su = g.log_scale[s][0].exp();
                let sv = g.log_scale[s][1].exp();
                let denom = n.dot(d);
                // No intersection when the ray is parallel to the plane or meets it behind the
                // near plane.
                let tt = if denom.abs() > 1e-14 { n.dot(mu - o) / denom } else { 0.0 };
                let (rho3d, zhit) = if denom.abs() > 1e-14 && c.to_camera(o + d * tt).z > NEAR {
                    let x = o + d * tt;
                    let (u, v) = ((x - mu).dot(col(0)) / su, (x - mu).dot(col(1)) / sv);
                    (u * u + v * v, tt)
                } else {
                    (f64::INFINITY, 0.0)
                };
                let (dx, dy) = (px as f64 + 0.5 - p.c2d[0], py as f64 + 0.5 - p.c2d[1]);
                let rho2d = 2.0 * (dx * dx + dy * dy);
                let (rho, z) = if rho3d <= rho2d { (rho3d, zhit) } else { (rho2d, p.depth) };
                let a = (p.alpha0 * (-0.5 * rho).exp()).min(0.99);
                if a < ALPHA_MIN {
                    continue;
                }
                if t * (1.0 - a) < 1e-4 {
                    break;
                }
                let wgt = a * t;
                let m = 100.0 / 99.8 * (1.0 - 0.2 / z);
                let f = [p.color[0], p.color[1], p.color[2], 1.0, z, p.normal[0], p.normal[1], p.normal[2]];
                for k in 0..8 {
                    acc[k] += wgt * f[k];
                }
                s1 += wgt * m;
                s2 += wgt * m * m;
                if t > 0.5 {
                    out.median[i] = z;
                }
                t *= 1.0 - a;
            }
            for k in 0..3 {
                out.rgb[3 * i + k] = (acc[k] + t * bg[k]).clamp(0.0, 1.0);
                out.normal_sum[3 * i + k] = acc[5 + k];
            }
            out.alpha[i] = acc[3];
            out.depth_sum[i] = acc[4];
            out.distortion[i] = acc[3] * s2 - s1 * s1;
        }
    }
    out
}
