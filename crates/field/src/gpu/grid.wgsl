// Multi-resolution 2-D grid on the device (`grid.rs`, issue 22): bilinear, border padding,
// pixel-centre convention (grid_sample, align_corners = False); levels concatenated.
// `shape` holds [levels, c, points, 0] and then (w, h, offset, 0) per level; `uv` the points
// (x 2) in [0, 1].

@group(0) @binding(0) var<storage, read> shape: array<u32>;
@group(0) @binding(1) var<storage, read> uv: array<f32>;

struct Taps {
    idx: vec4<u32>,
    w: vec4<f32>,
}

// The four cells and weights of point uv on level `l` (`BatchTaps::compute`).
fn taps(uv: vec2<f32>, l: u32) -> Taps {
    let w = shape[4u + 4u * l];
    let h = shape[5u + 4u * l];
    let off = shape[6u + 4u * l];
    let c = shape[1];
    let hx = f32(w - 1u);
    let hy = f32(h - 1u);
    let x = clamp(uv.x * f32(w) - 0.5, 0.0, hx);
    let y = clamp(uv.y * f32(h) - 0.5, 0.0, hy);
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    let xi = u32(x0);
    let yi = u32(y0);
    let x1 = min(xi + 1u, w - 1u);
    let y1 = min(yi + 1u, h - 1u);
    var t: Taps;
    t.idx = off + c * vec4<u32>(yi * w + xi, yi * w + x1, y1 * w + xi, y1 * w + x1);
    t.w = vec4<f32>((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
    return t;
}

// One invocation per (point, level); ids wrap into y past 65,535 workgroups of 64.
struct At {
    ok: bool,
    c: u32,
    // The (point, level)'s first feature in the n x (levels c) features.
    o: u32,
    t: Taps,
}

fn locate(gid: vec3<u32>) -> At {
    var a: At;
    let levels = shape[0];
    a.c = shape[1];
    let i = gid.x + gid.y * 65535u * 64u;
    a.ok = i < shape[2] * levels;
    if !a.ok {
        return a;
    }
    let p = i / levels;
    let l = i % levels;
    a.t = taps(vec2<f32>(uv[2u * p], uv[2u * p + 1u]), l);
    a.o = p * levels * a.c + l * a.c;
    return a;
}
