// The forward kernel: one workgroup per tile, one invocation per pixel, splats front to back
// (`forward::forward_body`). Writes the tile's `TileState` block: acc (CH x 256), t, last,
// med_idx, med (256 each), floats as bits.

@group(0) @binding(4) var<storage, read_write> state: array<u32>;

@compute @workgroup_size(16, 16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ti = wg.x + wg.y * 65535u;
    if ti >= params[3] {
        return;
    }
    let tl = tile(ti);
    let l = lid.x;
    let rr = lid.y;
    let px = rr * LANES + l;
    var running = rr < tl.rows && l < tl.cols;
    var t = 1.0;
    var acc = array<f32, 10>();
    var last = 0u;
    var med_idx = 0xffffffffu;
    var med = 0.0;
    let a = ranges[2u * ti];
    let b = ranges[2u * ti + 1u];
    let fx = f32(tl.ox) + 0.5;
    let fy = f32(tl.oy) + 0.5;
    for (var k = a; k < b && running; k++) {
        let s = pairs[k];
        if !covers(s, tl.ox, tl.oy, tl.cols, tl.rows, rr, l) {
            continue;
        }
        let h = pixel_hit(s, fx, fy, l, rr).h;
        if h.alpha < ALPHA_MIN {
            continue;
        }
        let test_t = t * (1.0 - h.alpha);
        if test_t < T_MIN {
            running = false;
            break;
        }
        let w = h.alpha * t;
        let f = channels(s, h.z);
        for (var c = 0u; c < CH; c++) {
            acc[c] += w * f[c];
        }
        let kk = k - a;
        if t > 0.5 {
            med = h.z;
            med_idx = kk;
        }
        last = kk + 1u;
        t = test_t;
    }
    let base = ti * (CH + 4u) * 256u;
    for (var c = 0u; c < CH; c++) {
        state[base + c * 256u + px] = bitcast<u32>(acc[c]);
    }
    state[base + CH * 256u + px] = bitcast<u32>(t);
    state[base + (CH + 1u) * 256u + px] = last;
    state[base + (CH + 2u) * 256u + px] = med_idx;
    state[base + (CH + 3u) * 256u + px] = bitcast<u32>(med);
}
