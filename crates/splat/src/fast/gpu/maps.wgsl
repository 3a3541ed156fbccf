// A resident render's maps from its tiles' state (`write_maps` / `raster::finish_pixel`), one
// workgroup per tile: maps holds, for N = w x h pixels, rgb (3N, pixel-major), alpha, depth
// sum, median, normal sum (3N) and distortion, N each, in that order (f32). params: the
// forward's (width, height, tiles per row, tiles, absgrad, background), then unclamped.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read_write> maps: array<f32>;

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
    if x >= w || y >= h {
        return;
    }
    let n = w * h;
    let i = y * w + x;
    let base = ti * (CH + 4u) * 256u;
    let px = lid.y * 16u + lid.x;
    var acc = array<f32, 10>();
    for (var c = 0u; c < CH; c++) {
        acc[c] = bitcast<f32>(state[base + c * 256u + px]);
    }
    let t = bitcast<f32>(state[base + CH * 256u + px]);
    for (var c = 0u; c < 3u; c++) {
        var v = acc[c] + t * bitcast<f32>(params[5u + c]);
        if params[8] == 0u {
            v = clamp(v, 0.0, 1.0);
        }
        maps[3u * i + c] = v;
        maps[6u * n + 3u * i + c] = acc[5u + c];
    }
    maps[3u * n + i] = acc[3];
    maps[4u * n + i] = acc[4];
    maps[5u * n + i] = bitcast<f32>(state[base + (CH + 3u) * 256u + px]);
    maps[9u * n + i] = acc[3] * acc[9] - acc[8] * acc[8];
}
