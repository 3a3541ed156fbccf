// The backward's per-pixel inputs from the loss gradients of a resident render's maps
// (`raster::pixel_grads`), one workgroup per tile, in the backward kernel's layout: per tile
// CH planes of channel gradients, the median-depth gradient, and a live flag, 256 each.
// dmaps has the layout of `maps.wgsl`. params: as `maps.wgsl`.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> dmaps: array<f32>;
@group(0) @binding(3) var<storage, read_write> grads: array<f32>;

const CH: u32 = 10u;

@compute @workgroup_size(16, 16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ti = wg.x + wg.y * 65535u;
    if ti >= params[3] {
        return;
    }
    let w = params[0];
    let h = params[1];
    let tw = params[2];
    let x = (ti % tw) * 16u + lid.x;
    let y = (ti / tw) * 16u + lid.y;
    let px = lid.y * 16u + lid.x;
    let out = ti * (CH + 2u) * 256u;
    var gc = array<f32, 10>();
    var gmed = 0.0;
    if x < w && y < h {
        let n = w * h;
        let i = y * w + x;
        let base = ti * (CH + 4u) * 256u;
        var acc = array<f32, 10>();
        for (var c = 0u; c < CH; c++) {
            acc[c] = bitcast<f32>(state[base + c * 256u + px]);
        }
        let t = bitcast<f32>(state[base + CH * 256u + px]);
        for (var c = 0u; c < 3u; c++) {
            let v = acc[c] + t * bitcast<f32>(params[5u + c]);
            if params[8] != 0u || (v >= 0.0 && v <= 1.0) {
                gc[c] = dmaps[3u * i + c];
            }
            gc[5u + c] = dmaps[6u * n + 3u * i + c];
        }
        let gd = dmaps[9u * n + i];
        gc[3] = dmaps[3u * n + i] + gd * acc[9];
        gc[4] = dmaps[4u * n + i];
        gc[8] = -2.0 * acc[8] * gd;
        gc[9] = acc[3] * gd;
        gmed = dmaps[5u * n + i];
    }
    var live = 0.0;
    for (var c = 0u; c < CH; c++) {
        grads[out + c * 256u + px] = gc[c];
        if gc[c] != 0.0 {
            live = 1.0;
        }
    }
    if gmed != 0.0 {
        live = 1.0;
    }
    grads[out + CH * 256u + px] = gmed;
    grads[out + (CH + 1u) * 256u + px] = live;
}
