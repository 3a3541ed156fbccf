// HexPlane / K-Planes on the device (`hexplane.rs`, issue 22): six planes per scale, bilinear
// with align_corners = True and border clamping, features multiplied across the planes and
// concatenated across scales. `shape` holds [points, c, scales, 0] and then, per (scale,
// plane), (offset, w, h, axes) with axes = first axis | second axis << 4; `coords` the points
// (x 4: x, y, z, t) in [0, 1]; `data` the planes' values.

@group(0) @binding(0) var<storage, read> shape: array<u32>;
@group(0) @binding(1) var<storage, read> coords: array<f32>;
@group(0) @binding(2) var<storage, read> data: array<f32>;

struct Tap {
    idx: vec4<u32>,
    w: vec4<f32>,
    fx: f32,
    fy: f32,
    ix: bool,
    iy: bool,
    // Plane width and height, and its two axes.
    pw: u32,
    ph: u32,
    a: u32,
    b: u32,
}

// The four cells and weights of point q on plane `pl` (scale s * 6 + plane).
fn tap(q: vec4<f32>, pl: u32) -> Tap {
    let o = 4u + 4u * pl;
    let off = shape[o];
    let w = shape[o + 1u];
    let h = shape[o + 2u];
    let a = shape[o + 3u] & 15u;
    let b = shape[o + 3u] >> 4u;
    let x = linear_tap(q[a], w);
    let y = linear_tap(q[b], h);
    let c = shape[1];
    var t: Tap;
    t.idx = off + c * vec4<u32>(y.i0 * w + x.i0, y.i0 * w + x.i1, y.i1 * w + x.i0, y.i1 * w + x.i1);
    t.w = vec4<f32>((1.0 - x.f) * (1.0 - y.f), x.f * (1.0 - y.f), (1.0 - x.f) * y.f, x.f * y.f);
    t.fx = x.f;
    t.fy = y.f;
    t.ix = x.inside;
    t.iy = y.inside;
    t.pw = w;
    t.ph = h;
    t.a = a;
    t.b = b;
    return t;
}

fn point(p: u32) -> vec4<f32> {
    return vec4<f32>(coords[4u * p], coords[4u * p + 1u], coords[4u * p + 2u], coords[4u * p + 3u]);
}

fn value(t: Tap, ch: u32) -> f32 {
    return t.w.x * data[t.idx.x + ch] + t.w.y * data[t.idx.y + ch] + t.w.z * data[t.idx.z + ch] + t.w.w * data[t.idx.w + ch];
}

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}
