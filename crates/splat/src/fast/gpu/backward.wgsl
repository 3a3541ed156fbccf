// The backward kernel: one workgroup per tile, one invocation per pixel, splats back to front
// (`backward::backward_body`); each splat's 20 gradient terms are summed over the tile's
// pixels by a fixed tree in workgroup memory and written to its pair's slot: all 20 in one
// tree where the device has 20 KiB of workgroup memory, else two trees of 10 (WebGPU
// guarantees 16 KiB). Reads the forward's `TileState` blocks and the per-pixel
// loss gradients (`TileGrad`: gc (CH x 256), gmed, live).

@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> grads: array<f32>;
@group(0) @binding(6) var<storage, read_write> out: array<f32>;

const G: u32 = 20u;
const HALF: u32 = {HALF}u;

var<workgroup> red: array<f32, {RED}>;
var<workgroup> wg_range: vec2<u32>;

@compute @workgroup_size(16, 16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    // Every invocation of a workgroup shares ti, so the early return is uniform.
    let ti = wg.x + wg.y * 65535u;
    if ti >= params[3] {
        return;
    }
    let tl = tile(ti);
    let l = lid.x;
    let rr = lid.y;
    let px = rr * LANES + l;
    let sb = ti * (CH + 4u) * 256u;
    let gb = ti * (CH + 2u) * 256u;
    var t = bitcast<f32>(state[sb + CH * 256u + px]);
    let last = state[sb + (CH + 1u) * 256u + px];
    let med_idx = state[sb + (CH + 2u) * 256u + px];
    var gc = array<f32, 10>();
    for (var c = 0u; c < CH; c++) {
        gc[c] = grads[gb + c * 256u + px];
    }
    let gmed = grads[gb + CH * 256u + px];
    let live = grads[gb + (CH + 1u) * 256u + px] > 0.0;
    let absgrad = params[4] != 0u;
    let bg = vec3<f32>(bitcast<f32>(params[5]), bitcast<f32>(params[6]), bitcast<f32>(params[7]));
    var suffix = array<f32, 10>(t * bg.x, t * bg.y, t * bg.z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    if lid.x == 0u && lid.y == 0u {
        wg_range = vec2<u32>(ranges[2u * ti], ranges[2u * ti + 1u]);
    }
    let range = workgroupUniformLoad(&wg_range);
    let n = range.y - range.x;
    let fx = f32(tl.ox) + 0.5;
    let fy = f32(tl.oy) + 0.5;
    for (var j = 0u; j < n; j++) {
        let kk = n - 1u - j;
        let s = pairs[range.x + kk];
        var acc = array<f32, 20>();
        if live && kk < last && covers(s, tl.ox, tl.oy, tl.cols, tl.rows, rr, l) {
            let p = pixel_hit(s, fx, fy, l, rr);
            let h = p.h;
            let dx = p.dx;
            let dy = p.dy;
            let hv = p.hv;
            let t2 = v3(s, 6u);
            if h.alpha >= ALPHA_MIN {
                let inv_one_m = 1.0 / (1.0 - h.alpha);
                let tb = t * inv_one_m;
                let w = h.alpha * tb;
                let f = channels(s, h.z);
                let dm = dist_dm(h.z);
                let m = f[8];
                var dalpha = 0.0;
                for (var c = 0u; c < CH; c++) {
                    dalpha += gc[c] * (tb * f[c] - suffix[c] * inv_one_m);
                    suffix[c] += w * f[c];
                }
                for (var c = 0u; c < 3u; c++) {
                    acc[c] = w * gc[c];
                    acc[3u + c] = w * gc[5u + c];
                }
                var dz = w * (gc[4] + gc[8] * dm + gc[9] * 2.0 * m * dm);
                if med_idx == kk {
                    dz += gmed;
                }
                var drho = 0.0;
                if h.live {
                    drho = -0.5 * h.alpha * dalpha;
                    acc[6] = dalpha * h.g;
                }
                if h.use3d {
                    let du = 2.0 * h.u * drho + dz * t2.x;
                    let dv = 2.0 * h.v * drho + dz * t2.y;
                    let inv = 1.0 / h.q.z;
                    let dq = vec3<f32>(du * inv, dv * inv, -(du * h.q.x + dv * h.q.y) * inv * inv);
                    let dhu = vec3<f32>(hv.y * dq.z - hv.z * dq.y, hv.z * dq.x - hv.x * dq.z, hv.x * dq.y - hv.y * dq.x);
                    let dhv = vec3<f32>(dq.y * h.hu.z - dq.z * h.hu.y, dq.z * h.hu.x - dq.x * h.hu.z, dq.x * h.hu.y - dq.y * h.hu.x);
                    let direct = vec3<f32>(dz * h.u, dz * h.v, dz);
                    for (var c = 0u; c < 3u; c++) {
                        acc[7u + c] = -dhu[c];
                        acc[10u + c] = -dhv[c];
                        acc[13u + c] = direct[c] + dx * dhu[c] + dy * dhv[c];
                    }
                    if absgrad {
                        acc[18] = abs(dhu.z);
                        acc[19] = abs(dhv.z);
                    }
                } else {
                    let dc = vec2<f32>(-4.0 * drho * dx, -4.0 * drho * dy);
                    acc[15] = dz;
                    acc[16] = dc.x;
                    acc[17] = dc.y;
                    if absgrad {
                        let share = splats[s * REC + 18u];
                        acc[18] = abs(share * dc.x);
                        acc[19] = abs(share * dc.y);
                    }
                }
                t = tb;
            }
        }
        let me = rr * LANES + l;
        for (var half = 0u; half < G / HALF; half++) {
            for (var c = 0u; c < HALF; c++) {
                red[me * HALF + c] = acc[half * HALF + c];
            }
            workgroupBarrier();
            for (var stride = 128u; stride > 0u; stride = stride / 2u) {
                if me < stride {
                    for (var c = 0u; c < HALF; c++) {
                        red[me * HALF + c] += red[(me + stride) * HALF + c];
                    }
                }
                workgroupBarrier();
            }
            if me == 0u {
                for (var c = 0u; c < HALF; c++) {
                    out[(range.x + kk) * G + half * HALF + c] = red[c];
                }
            }
            workgroupBarrier();
        }
    }
}
