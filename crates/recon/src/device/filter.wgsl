// One pass of the separable 11-tap Gaussian filter with half-sample-symmetric (reflect)
// padding over a stack of maps, or its adjoint (`loss::filter_into`), along x or y.
// params: width, height, maps, axis (0 x, 1 y), adjoint, then the 11 taps as f32 bits.
// Images must be at least 6 pixels each way (one reflection covers the 5-pixel border).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn refl(q: i32, n: i32) -> i32 {
    if q < 0 {
        return -q - 1;
    }
    if q >= n {
        return 2 * n - q - 1;
    }
    return q;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let j = gid.x + gid.y * nw.x * 64u;
    let w = params[0];
    let h = params[1];
    let np = w * h;
    if j >= np * params[2] {
        return;
    }
    let map = j / np;
    let i = j % np;
    let x = i32(i % w);
    let y = i32(i / w);
    let axis = params[3];
    var n = i32(w);
    var p = x;
    var stride = 1;
    if axis == 1u {
        n = i32(h);
        p = y;
        stride = i32(w);
    }
    // Index of the line's sample 0.
    let line = i32(map * np) + i32(i) - p * stride;
    var acc = 0.0;
    if params[4] == 0u {
        for (var t = 0; t < 11; t++) {
            acc += bitcast<f32>(params[5 + t]) * src[line + refl(p + t - 5, n) * stride];
        }
    } else {
        // in[p] = sum_t k_t sum_{o : refl(o + t - 5) = p} out[o]; q = o + t - 5 is p, its
        // mirror below 0 (p <= 4) or its mirror past the end (p >= n - 5).
        for (var t = 0; t < 11; t++) {
            let k = bitcast<f32>(params[5 + t]);
            var o = p - t + 5;
            if o >= 0 && o < n {
                acc += k * src[line + o * stride];
            }
            if p <= 4 {
                o = -p - 1 - t + 5;
                if o >= 0 && o < n {
                    acc += k * src[line + o * stride];
                }
            }
            if p >= n - 5 {
                o = 2 * n - p - 1 - t + 5;
                if o >= 0 && o < n {
                    acc += k * src[line + o * stride];
                }
            }
        }
    }
    dst[j] = acc;
}
