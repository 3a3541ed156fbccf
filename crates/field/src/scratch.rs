//! Per-chunk gradient accumulators for the encodings' backward passes: a fixed number of
//! buffers filled in parallel and reduced in chunk order (so results do not depend on the
//! thread count), kept between calls so that the steady state does not allocate.

use crate::real::Real;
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
