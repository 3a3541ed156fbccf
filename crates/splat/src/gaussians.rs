//! 2D Gaussian surfels and their PLY file in the 3DGS/2DGS layout (docs/INTERFACES.md): x y z,
//! nx ny nz, f_dc_0..2, f_rest_* (channel-major), opacity (logit), scale_0..1 (log),
//! rot_0..3 (w x y z).

use crate::sh;
use std::path::Path;
use uf_io::ply::{read_vertices, write_vertices, VertexTable};
use uf_io::Error;

/// Structure of arrays; SH coefficients stored [splat][coeff][channel] (16 x 3 per splat,
/// unused coefficients zero).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gaussians {
    pub mean: Vec<[f64; 3]>,
    /// Unnormalised quaternion (w, x, y, z).
    pub quat: Vec<[f64; 4]>,
    pub log_scale: Vec<[f64; 2]>,
    pub opacity: Vec<f64>,
    pub sh: Vec<[[f64; 3]; 16]>,
    pub sh_degree: usize,
}

impl Gaussians {
    pub fn len(&self) -> usize {
        self.mean.len()
    }

    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
        fin(self.mean.as_flattened())
            && fin(self.quat.as_flattened())
            && fin(self.log_scale.as_flattened())
            && fin(&self.opacity)
            && fin(self.sh.as_flattened().as_flattened())
    }

    pub fn push(&mut self, mean: [f64; 3], quat: [f64; 4], log_scale: [f64; 2], opacity: f64, rgb: [f64; 3]) {
        self.mean.push(mean);
        self.quat.push(quat);
        self.log_scale.push(log_scale);
        self.opacity.push(opacity);
        let mut s = [[0.0; 3]; 16];
        for c in 0..3 {
            s[0][c] = (rgb[c] - 0.5) / sh::C0;
        }
        self.sh.push(s);
    }

    /// The splats `src` of `self`, in that order (repeats allowed): selection by lifespan,
    /// pruning and cloning are all this gather, one per parameter of `params::NAMES`.
    pub fn gather(&self, src: &[usize]) -> Gaussians {
        let mut out = Gaussians::default();
        self.gather_into(src, &mut out);
        out
    }

    /// [`Gaussians::gather`] into `out`, reusing its allocations.
    pub fn gather_into(&self, src: &[usize], out: &mut Gaussians) {
        fn pick<T: Copy>(v: &[T], src: &[usize], out: &mut Vec<T>) {
            out.clear();
            out.extend(src.iter().map(|&i| v[i]));
        }
        pick(&self.mean, src, &mut out.mean);
        pick(&self.quat, src, &mut out.quat);
        pick(&self.log_scale, src, &mut out.log_scale);
        pick(&self.opacity, src, &mut out.opacity);
        pick(&self.sh, src, &mut out.sh);
        out.sh_degree = self.sh_degree;
    }

    /// A copy of `src` in `self`, reusing its allocations.
    pub fn copy_from(&mut self, src: &Gaussians) {
        self.mean.clone_from(&src.mean);
        self.quat.clone_from(&src.quat);
        self.log_scale.clone_from(&src.log_scale);
        self.opacity.clone_from(&src.opacity);
        self.sh.clone_from(&src.sh);
        self.sh_degree = src.sh_degree;
    }

    /// Unit normal (third rotation column) of splat i.
    pub fn normal(&self, i: usize) -> [f64; 3] {
        let r = crate::project::rotation(crate::project::normalize_quat(self.quat[i]).0);
        [r[0][2], r[1][2], r[2][2]]
    }

    pub fn write_ply(&self, path: &Path) -> Result<(), Error> {
        let n = self.len();
        let rest = sh::coeffs(self.sh_degree) - 1;
        let mut cols: Vec<(String, Vec<f32>)> = Vec::new();
        let mut col = |name: String, f: &dyn Fn(usize) -> f64| cols.push((name, (0..n).map(|i| f(i) as f32).collect()));
        for (k, a) in ["x", "y", "z"].iter().enumerate() {
            col(a.to_string(), &|i| self.mean[i][k]);
        }
        for (k, a) in ["nx", "ny", "nz"].iter().enumerate() {
            col(a.to_string(), &|i| self.normal(i)[k]);
        }
        for c in 0..3 {
            col(format!("f_dc_{c}"), &|i| self.sh[i][0][c]);
        }
        for c in 0..3 {
            for k in 0..rest {
                col(format!("f_rest_{}", c * rest + k), &|i| self.sh[i][k + 1][c]);
            }
        }
        col("opacity".into(), &|i| self.opacity[i]);
        for k in 0..2 {
            col(format!("scale_{k}"), &|i| self.log_scale[i][k]);
        }
        for k in 0..4 {
            col(format!("rot_{k}"), &|i| self.quat[i][k]);
        }
        write_vertices(path, &VertexTable { columns: cols, rgb: None })
    }

    pub fn read_ply(path: &Path) -> Result<Gaussians, Error> {
        let t = read_vertices(path)?;
        let get = |name: &str| t.column(name).ok_or_else(|| Error::new(path, format!("not a Gaussian PLY: no '{name}' property")));
        let n = t.len();
        let rest_count = (0..).take_while(|k| t.column(&format!("f_rest_{k}")).is_some()).count();
        let per = rest_count / 3;
        let degree = match per {
            0 => 0,
            3 => 1,
            8 => 2,
            15 => 3,
            _ => return Err(Error::new(path, format!("{rest_count} f_rest properties do not match an SH degree"))),
        };
        let (x, y, z) = (get("x")?, get("y")?, get("z")?);
        let dc = [get("f_dc_0")?, get("f_dc_1")?, get("f_dc_2")?];
        let op = get("opacity")?;
        let sc = [get("scale_0")?, get("scale_1")?];
        let rot = [get("rot_0")?, get("rot_1")?, get("rot_2")?, get("rot_3")?];
        let mut g = Gaussians { sh_degree: degree, ..Default::default() };
        for i in 0..n {
            let mut s = [[0.0; 3]; 16];
            for c in 0..3 {
                s[0][c] = dc[c][i] as f64;
                for k in 0..per {
                    s[k + 1][c] = t.column(&format!("f_rest_{}", c * per + k)).unwrap()[i] as f64;
                }
            }
            g.mean.push([x[i] as f64, y[i] as f64, z[i] as f64]);
            g.quat.push([rot[0][i] as f64, rot[1][i] as f64, rot[2][i] as f64, rot[3][i] as f64]);
            g.log_scale.push([sc[0][i] as f64, sc[1][i] as f64]);
            g.opacity.push(op[i] as f64);
            g.sh.push(s);
        }
        let bad = g
            .mean
            .iter()
            .flatten()
            .chain(g.quat.iter().flatten())
            .chain(g.log_scale.iter().flatten())
            .chain(g.opacity.iter())
            .chain(g.sh.iter().flatten().flatten())
            .any(|v| !v.is_finite());
        if bad {
            return Err(Error::new(path, "Gaussian PLY has non-finite values"));
        }
        Ok(g)
    }
}
