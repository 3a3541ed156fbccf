//! Per-chunk gradient accumulators for the encodings' backward passes: a fixed number of
//! buffers filled in parallel and reduced in chunk order (so results do not depend on the
//! thread count), kept between calls so that the steady state does not allocate.

use crate::scalar::Real;
use rayon::prelude::*;

/// Number of accumulators (fixed for determinism).
pub const CHUNKS: usize = 16;

#[derive(Default)]
pub struct Scratch<T> {
    accs: Vec<Vec<T>>,
}

impl<T: Real> Scratch<T> {
    /// CHUNKS zeroed accumulators of `len` values each.
    pub fn reset(&mut self, len: usize) -> &mut [Vec<T>] {
        self.accs.resize_with(CHUNKS, Vec::new);
        self.accs.par_iter_mut().for_each(|a| {
            a.clear();
            a.resize(len, T::ZERO);
        });
        &mut self.accs
    }

    /// Splits points 0..n into CHUNKS ranges, calls `scatter(p, acc)` for each point into its
    /// range's zeroed accumulator (of `len` values), then adds the accumulators into `grad`.
    pub fn scatter_reduce(&mut self, len: usize, n: usize, grad: &mut [T], scatter: impl Fn(usize, &mut [T]) + Sync) {
        let per = n.div_ceil(CHUNKS).max(1);
        self.reset(len).par_iter_mut().enumerate().for_each(|(ci, acc)| {
            for p in ci * per..((ci + 1) * per).min(n) {
                scatter(p, acc);
            }
        });
        self.reduce_into(grad);
    }

    /// grad += the accumulators, summed in chunk order, in parallel over the values.
    pub fn reduce_into(&self, grad: &mut [T]) {
        const SPAN: usize = 4096;
        grad.par_chunks_mut(SPAN).enumerate().for_each(|(j, gs)| {
            for acc in &self.accs {
                for (g, &a) in gs.iter_mut().zip(&acc[j * SPAN..]) {
                    *g += a;
                }
            }
        });
    }
}
