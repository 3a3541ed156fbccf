//! Stage 2 normal terms (docs/METHOD.md §2), each a mean over the image:
//! - 2DGS normal consistency: alpha * (1 - n_r . N(d_r)), n_r the rendered normal (weighted
//!   sum, world space), N(d_r) the normal of the rendered expected depth, alpha not
//!   differentiated (as 2DGS);
//! - rendered-normal prior: c * (1 - n_r . N_a), N_a the normal of the aligned depth, c its
//!   confidence;
//! - depth-normal prior: c * (1 - N(d_r) . N_a).
//!
//! Gradients go to the rendered normal sum, depth sum and alpha.

use crate::loss::zeroed;
use uf_geom::depth_normals::{depth_normals, depth_normals_backward, depth_normals_into};
use uf_geom::{DMat3, DVec3};

/// Weights of the three terms.
#[derive(Clone, Copy, Debug, Default)]
pub struct NormalWeights {
    pub consistency: f64,
    pub rendered_prior: f64,
    pub depth_prior: f64,
}

/// Below this alpha the expected depth is not defined (as `depth_l1`).
const MIN_ALPHA: f64 = 0.05;

/// World-space unit normals of a z-depth map (0 = no depth), facing the camera.
pub fn prior_normals(depth: &[f32], rot: DMat3, rays: &[DVec3], w: usize, h: usize) -> Vec<Option<DVec3>> {
    let d: Vec<f64> = depth.iter().map(|&v| v as f64).collect();
    depth_normals(&d, rays, w, h).into_iter().map(|n| n.map(|(v, _)| -(rot * v))).collect()
}

/// Gradients of `normal_terms` w.r.t. the rendered maps.
#[derive(Clone, Default)]
pub struct NormalGrad {
    pub normal_sum: Vec<f64>,
    pub depth_sum: Vec<f64>,
    pub alpha: Vec<f64>,
}

/// The prior normals of one target and their per-pixel confidence.
pub struct Prior<'a> {
    pub normals: &'a [Option<DVec3>],
    pub conf: &'a [f32],
}

/// The rendered maps the terms read.
pub struct Maps<'a> {
    pub normal_sum: &'a [f64],
    pub depth_sum: &'a [f64],
    pub alpha: &'a [f64],
    /// The consistency term's per-pixel factor: the rendered alpha, held constant (2DGS
    /// detaches it).
    pub alpha_weight: &'a [f64],
}

/// The view the maps come from: camera-to-world rotation and camera-space pixel rays (z = 1).
pub struct View<'a> {
    pub rot: DMat3,
    pub rays: &'a [DVec3],
    pub w: usize,
    pub h: usize,
}

/// Weighted sum of the normal terms and its gradients.
pub fn normal_terms(m: &Maps, prior: Option<Prior>, v: &View, wt: NormalWeights) -> (f64, NormalGrad) {
    let mut g = NormalGrad::default();
    let l = normal_terms_into(m, prior, v, wt, &mut g, &mut NormalBuffers::default());
    (l, g)
}

/// The working maps of `normal_terms_into`, kept across views.
#[derive(Clone, Default)]
pub struct NormalBuffers {
    /// Expected depth, its normals, and their gradients (world, then camera frame) and the
    /// depth's.
    e: Vec<f64>,
    nd: Vec<Option<(DVec3, f64)>>,
    g_nd: Vec<DVec3>,
    g_cam: Vec<DVec3>,
    ge: Vec<f64>,
}

/// [`normal_terms`] with its gradients written to `out` and its working maps in `b`.
pub fn normal_terms_into(m: &Maps, prior: Option<Prior>, v: &View, wt: NormalWeights, out: &mut NormalGrad, b: &mut NormalBuffers) -> f64 {
    let (Maps { normal_sum, depth_sum, alpha, alpha_weight }, View { rot, rays, w, h }) = (m, v);
    let (rot, w, h) = (*rot, *w, *h);
    let np = w * h;
    let k = 1.0 / np as f64;
    let NormalBuffers { e, nd, g_nd, g_cam, ge } = b;
    e.clear();
    e.extend((0..np).map(|i| if alpha[i] > MIN_ALPHA { depth_sum[i] / alpha[i] } else { 0.0 }));
    depth_normals_into(e, rays, w, h, nd);
    let world = |i: usize| nd[i].map(|(v, _)| -(rot * v));
    let nr = |i: usize| DVec3::new(normal_sum[3 * i], normal_sum[3 * i + 1], normal_sum[3 * i + 2]);
    let mut loss = 0.0;
    let g_nr = &mut out.normal_sum;
    zeroed(g_nr, 3 * np);
    g_nd.clear();
    g_nd.resize(np, DVec3::ZERO);
    for i in 0..np {
        let mut gn = DVec3::ZERO;
        let ndi = world(i);
        if let Some(ndw) = ndi {
            let a = alpha_weight[i] * k * wt.consistency;
            loss += a * (1.0 - nr(i).dot(ndw));
            gn -= ndw * a;
            g_nd[i] -= nr(i) * a;
        }
        if let Some(p) = &prior {
            if let Some(na) = p.normals[i] {
                let c = p.conf[i] as f64 * k;
                loss += c * wt.rendered_prior * (1.0 - nr(i).dot(na));
                gn -= na * (c * wt.rendered_prior);
                if let Some(ndw) = ndi {
                    loss += c * wt.depth_prior * (1.0 - ndw.dot(na));
                    g_nd[i] -= na * (c * wt.depth_prior);
                }
            }
        }
        g_nr[3 * i..3 * i + 3].copy_from_slice(&gn.to_array());
    }
    // World, camera-facing normal = -R n_cam: back to the camera-frame cross-product normal.
    let rt = rot.transpose();
    g_cam.clear();
    g_cam.extend(g_nd.iter().map(|v| -(rt * *v)));
    zeroed(ge, np);
    depth_normals_backward(e, rays, w, nd, g_cam, 1.0, ge);
    let (gd, ga) = (&mut out.depth_sum, &mut out.alpha);
    zeroed(gd, np);
    zeroed(ga, np);
    for i in 0..np {
        if alpha[i] > MIN_ALPHA && ge[i] != 0.0 {
            gd[i] = ge[i] / alpha[i];
            ga[i] = -ge[i] * depth_sum[i] / (alpha[i] * alpha[i]);
        }
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::{depth_normals::pixel_rays, Camera, Split};

    fn setup() -> (Camera, Vec<DVec3>, usize, usize) {
        let (w, h) = (10, 8);
        let cam = Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.5, -3.0, 1.2), DVec3::ZERO, DVec3::Z);
        let rays = pixel_rays(&cam);
        (cam, rays, w, h)
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (cam, rays, w, h) = setup();
        let np = w * h;
        let wave = |i: usize, a: f64, b: f64| (a * (i % w) as f64 + b * (i / w) as f64).sin();
        let alpha: Vec<f64> = (0..np).map(|i| 0.6 + 0.3 * wave(i, 0.7, 0.4)).collect();
        let depth_sum: Vec<f64> = (0..np).map(|i| alpha[i] * (3.0 + 0.3 * wave(i, 0.5, 0.9))).collect();
        let normal_sum: Vec<f64> = (0..3 * np).map(|j| 0.5 * wave(j, 0.37, 0.11) - 0.2).collect();
        let prior_depth: Vec<f32> = (0..np).map(|i| if i % 11 == 3 { 0.0 } else { (3.1 + 0.2 * wave(i, 0.3, 0.6)) as f32 }).collect();
        let conf: Vec<f32> = (0..np).map(|i| 0.5 + 0.4 * wave(i, 0.2, 0.8) as f32).collect();
        let rot = cam.rotation();
        let pn = prior_normals(&prior_depth, rot, &rays, w, h);
        let wt = NormalWeights { consistency: 0.7, rendered_prior: 1.3, depth_prior: 0.9 };
        let v = View { rot, rays: &rays, w, h };
        let f = |ns: &[f64], ds: &[f64], al: &[f64]| {
            let m = Maps { normal_sum: ns, depth_sum: ds, alpha: al, alpha_weight: &alpha };
            normal_terms(&m, Some(Prior { normals: &pn, conf: &conf }), &v, wt).0
        };
        let m = Maps { normal_sum: &normal_sum, depth_sum: &depth_sum, alpha: &alpha, alpha_weight: &alpha };
        let (_, g) = normal_terms(&m, Some(Prior { normals: &pn, conf: &conf }), &v, wt);
        let e = 1e-6;
        let check = |name: &str, x: &[f64], grad: &[f64], eval: &dyn Fn(&[f64]) -> f64| {
            for i in 0..x.len() {
                let (mut p, mut m) = (x.to_vec(), x.to_vec());
                p[i] += e;
                m[i] -= e;
                let fd = (eval(&p) - eval(&m)) / (2.0 * e);
                assert!((fd - grad[i]).abs() <= 1e-8 + 1e-4 * fd.abs(), "{name}[{i}]: fd {fd} vs {}", grad[i]);
            }
        };
        check("normal_sum", &normal_sum, &g.normal_sum, &|x| f(x, &depth_sum, &alpha));
        check("depth_sum", &depth_sum, &g.depth_sum, &|x| f(&normal_sum, x, &alpha));
        check("alpha", &alpha, &g.alpha, &|x| f(&normal_sum, &depth_sum, x));
    }

    #[test]
    fn a_rendered_plane_matching_its_prior_costs_nothing() {
        let (cam, rays, w, h) = setup();
        let np = w * h;
        let rot = cam.rotation();
        // A plane in the camera frame: z = 3 + 0.2 x_cam  (through depth = 3 / (1 - 0.2 r_x)).
        let d: Vec<f64> = rays.iter().map(|r| 3.0 / (1.0 - 0.2 * r.x)).collect();
        let pn = prior_normals(&d.iter().map(|&v| v as f32).collect::<Vec<_>>(), rot, &rays, w, h);
        let n_world = pn[w + 1].unwrap();
        let alpha = vec![1.0; np];
        let normal_sum: Vec<f64> = (0..np).flat_map(|_| n_world.to_array()).collect();
        let conf = vec![1.0f32; np];
        let wt = NormalWeights { consistency: 1.0, rendered_prior: 1.0, depth_prior: 1.0 };
        let m = Maps { normal_sum: &normal_sum, depth_sum: &d, alpha: &alpha, alpha_weight: &alpha };
        let (l, _) = normal_terms(&m, Some(Prior { normals: &pn, conf: &conf }), &View { rot, rays: &rays, w, h }, wt);
        assert!(l.abs() < 1e-6, "{l}");
        // The normal faces the camera: it points against the viewing ray.
        assert!(n_world.dot(rot * rays[w + 1]) < 0.0);
    }
}
