//! The Stage 1 view encoding (paper eq. 3, docs/METHOD.md §1): the spatial grid E_k(u) plus the depth
//! grid z_k(D) of the same width, summed, in one pass over the points (forward writes each
//! feature row once; backward reads each gradient row once), instead of one pass per grid.

use crate::grid::{Grid1D, MultiGrid2D};
use crate::scalar::Real;
use crate::scratch::{Scratch, CHUNKS};
use crate::BLOCK;
use rayon::prelude::*;

/// out (n x grid.n_out()) = grid(uv) + zgrid(u).
pub fn forward<T: Real>(grid: &MultiGrid2D<T>, zgrid: &Grid1D<T>, uv: &[T], u: &[T], out: &mut [T]) {
    let no = grid.n_out();
    assert_eq!(zgrid.c, no, "the depth grid must have the spatial grid's width");
    out.par_chunks_mut(BLOCK * no).enumerate().for_each(|(bi, o)| {
        let p0 = bi * BLOCK;
        let np = o.len() / no;
        grid.encode_points(&uv[2 * p0..2 * (p0 + np)], o);
        for (r, orow) in o.chunks_mut(no).enumerate() {
            zgrid.add_point(u[p0 + r], orow);
        }
    });
}

/// Reusable accumulators of `backward`.
#[derive(Default)]
pub struct EncodingScratch<T> {
    grid: Scratch<T>,
    zgrid: Scratch<T>,
}

/// Accumulates dL/d(grid data) into `g_grid` and dL/d(zgrid data) into `g_z` from dout.
#[allow(clippy::too_many_arguments)]
pub fn backward<T: Real>(
    grid: &MultiGrid2D<T>,
    zgrid: &Grid1D<T>,
    uv: &[T],
    u: &[T],
    dout: &[T],
    g_grid: &mut [T],
    g_z: &mut [T],
    scratch: &mut EncodingScratch<T>,
) {
    let no = grid.n_out();
    let n = u.len();
    let per = n.div_ceil(CHUNKS).max(1);
    let ag = scratch.grid.reset(grid.data.len());
    let az = scratch.zgrid.reset(zgrid.data.len());
    ag.par_iter_mut().zip(az.par_iter_mut()).enumerate().for_each(|(ci, (acc_g, acc_z))| {
        let r = ci * per..((ci + 1) * per).min(n);
        if r.is_empty() {
            return;
        }
        grid.scatter_points(&uv[2 * r.start..2 * r.end], &dout[r.start * no..r.end * no], acc_g);
        for p in r {
            zgrid.scatter_point(u[p], &dout[p * no..(p + 1) * no], acc_z);
        }
    });
    scratch.grid.reduce_into(g_grid);
    scratch.zgrid.reduce_into(g_z);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fused_pass_equals_the_two_grids_separately() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
        let grid: MultiGrid2D<f64> = MultiGrid2D::new(&[(5, 4), (9, 7)], 3, 0.5, &mut rng);
        let zgrid: Grid1D<f64> = Grid1D::new(11, 6, 0.5, &mut rng);
        let n = 3 * BLOCK + 17;
        let uv: Vec<f64> = (0..2 * n).map(|i| ((i * 7919) % 1000) as f64 / 1000.0).collect();
        let u: Vec<f64> = (0..n).map(|i| ((i * 104729) % 997) as f64 / 997.0).collect();
        let mut fused = vec![0.0; n * 6];
        forward(&grid, &zgrid, &uv, &u, &mut fused);
        let mut sep = vec![0.0; n * 6];
        grid.forward(&uv, &mut sep);
        zgrid.forward_add(&u, &mut sep);
        assert!(fused.iter().zip(&sep).all(|(a, b)| (a - b).abs() < 1e-12));
        let dout: Vec<f64> = (0..n * 6).map(|i| ((i * 31) % 17) as f64 / 17.0 - 0.5).collect();
        let (mut gg, mut gz) = (vec![0.0; grid.data.len()], vec![0.0; zgrid.data.len()]);
        backward(&grid, &zgrid, &uv, &u, &dout, &mut gg, &mut gz, &mut EncodingScratch::default());
        let (mut gg2, mut gz2) = (vec![0.0; grid.data.len()], vec![0.0; zgrid.data.len()]);
        grid.backward(&uv, &dout, &mut gg2, None);
        zgrid.backward(&u, &dout, &mut gz2, None);
        assert!(gg.iter().zip(&gg2).all(|(a, b)| (a - b).abs() < 1e-9));
        assert!(gz.iter().zip(&gz2).all(|(a, b)| (a - b).abs() < 1e-9));
        assert!(gz.iter().any(|v| v.abs() > 1e-3) && gg.iter().any(|v| v.abs() > 1e-3));
    }
}
