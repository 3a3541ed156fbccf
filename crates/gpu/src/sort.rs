//! Device primitives the per-view set-up of a resident rasteriser needs: an exclusive prefix
//! sum of u32 words and a stable least-significant-digit radix sort of (u32 key, u32 value)
//! pairs, 4 bits per pass. Both are deterministic: no atomics decide where anything goes.

use crate::{word, Gpu, Kernel};

/// Words a scan block covers (`scan.wgsl`: 256 invocations x 4).
const SCAN_BLOCK: usize = 1024;
/// Keys a sort block covers (`sort_*.wgsl`: one per invocation).
const SORT_BLOCK: usize = 256;

/// The compiled scan and sort kernels of one device.
pub struct Sorter {
    scan_block: Kernel,
    scan_add: Kernel,
    hist: Kernel,
    scatter: Kernel,
}

impl Sorter {
    pub fn new(gpu: &Gpu) -> Result<Sorter, String> {
        let scan = include_str!("scan.wgsl");
        Ok(Sorter {
            scan_block: gpu.kernel("scan blocks", scan, "block")?,
            scan_add: gpu.kernel("scan offsets", scan, "add")?,
            hist: gpu.kernel("radix histogram", include_str!("sort_hist.wgsl"), "main")?,
            scatter: gpu.kernel("radix scatter", include_str!("sort_scatter.wgsl"), "main")?,
        })
    }

    /// Replaces the first `n` words of `data` by their exclusive prefix sum (the first becomes
    /// 0). For the total as well, append a 0 and scan n + 1 words.
    pub fn scan(&self, gpu: &Gpu, data: &wgpu::Buffer, n: usize) -> Result<(), String> {
        if n == 0 {
            return Ok(());
        }
        let blocks = n.div_ceil(SCAN_BLOCK);
        let params = gpu.upload("scan params", &[word(n)?, word(blocks)?])?;
        let sums = gpu.zeros("scan sums", blocks)?;
        gpu.dispatch(&self.scan_block, &[&params, data, &sums], word(blocks)?);
        if blocks > 1 {
            self.scan(gpu, &sums, blocks)?;
            gpu.dispatch(&self.scan_add, &[&params, data, &sums], word(blocks)?);
        }
        Ok(())
    }

    /// Sorts the first `n` (key, value) pairs by the low `bits` bits of the key, stably (equal
    /// keys keep their order); returns the sorted keys and values, which may be the buffers
    /// given or two new ones. Keys must be zero above `bits`.
    pub fn sort(
        &self,
        gpu: &Gpu,
        keys: wgpu::Buffer,
        vals: wgpu::Buffer,
        n: usize,
        bits: u32,
    ) -> Result<(wgpu::Buffer, wgpu::Buffer), String> {
        if n <= 1 || bits == 0 {
            return Ok((keys, vals));
        }
        let blocks = n.div_ceil(SORT_BLOCK);
        let hist = gpu.zeros("radix histogram", 16 * blocks)?;
        let (mut k_in, mut v_in) = (keys, vals);
        let (mut k_out, mut v_out) = (gpu.zeros("sorted keys", n)?, gpu.zeros("sorted values", n)?);
        for shift in (0..bits).step_by(4) {
            let params = gpu.upload("radix params", &[word(n)?, shift, word(blocks)?])?;
            gpu.dispatch(&self.hist, &[&params, &k_in, &hist], word(blocks)?);
            self.scan(gpu, &hist, 16 * blocks)?;
            gpu.dispatch(&self.scatter, &[&params, &k_in, &v_in, &hist, &k_out, &v_out], word(blocks)?);
            std::mem::swap(&mut k_in, &mut k_out);
            std::mem::swap(&mut v_in, &mut v_out);
        }
        Ok((k_in, v_in))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{open, Choice};

    fn device() -> Option<std::sync::Arc<Gpu>> {
        let g = open(Choice::Gpu).ok().flatten();
        if g.is_none() {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
        }
        g
    }

    /// A small deterministic generator (the crate has no rand dependency).
    fn lcg(seed: &mut u64) -> u32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 33) as u32
    }

    #[test]
    fn scan_matches_the_host_over_block_boundaries() {
        let Some(gpu) = device() else { return };
        let s = Sorter::new(&gpu).unwrap();
        let mut seed = 7;
        // One block, a partial one, several levels of block sums (1024^2 + 5 needs three).
        for n in [1, 5, 1023, 1024, 1025, 70_001, 1024 * 1024 + 5] {
            let data: Vec<u32> = (0..n).map(|_| lcg(&mut seed) % 9).collect();
            let buf = gpu.upload("data", &[data.clone(), vec![0]].concat()).unwrap();
            s.scan(&gpu, &buf, n + 1).unwrap();
            let got: Vec<u32> = gpu.read(&buf, n + 1).unwrap();
            let mut want = Vec::with_capacity(n + 1);
            let mut acc = 0u32;
            for &x in &data {
                want.push(acc);
                acc += x;
            }
            want.push(acc);
            assert_eq!(got, want, "n = {n}");
        }
    }

    #[test]
    fn radix_sort_is_stable_and_matches_the_host() {
        let Some(gpu) = device() else { return };
        let s = Sorter::new(&gpu).unwrap();
        let mut seed = 11;
        for (n, bits) in [(2usize, 4u32), (300, 8), (256 * 40 + 17, 13), (100_000, 32), (5_000, 3)] {
            let mask = if bits == 32 { u32::MAX } else { (1u32 << bits) - 1 };
            // Few distinct keys as well as many, so that stability is exercised.
            let keys: Vec<u32> = (0..n).map(|i| if i % 3 == 0 { lcg(&mut seed) & mask } else { (lcg(&mut seed) % 7) & mask }).collect();
            let vals: Vec<u32> = (0..n as u32).collect();
            let (k, v) = s.sort(&gpu, gpu.upload("k", &keys).unwrap(), gpu.upload("v", &vals).unwrap(), n, bits).unwrap();
            let (gk, gv): (Vec<u32>, Vec<u32>) = (gpu.read(&k, n).unwrap(), gpu.read(&v, n).unwrap());
            let mut want: Vec<(u32, u32)> = keys.iter().copied().zip(vals.iter().copied()).collect();
            want.sort_by_key(|p| p.0); // stable
            assert_eq!(gk, want.iter().map(|p| p.0).collect::<Vec<_>>(), "keys, n = {n}");
            assert_eq!(gv, want.iter().map(|p| p.1).collect::<Vec<_>>(), "values (stability), n = {n}");
        }
    }
}
