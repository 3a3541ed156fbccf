@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// One invocation per (point, scale): the product over the six planes per channel.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    let scales = shape[2];
    if i >= shape[0] * scales {
        return;
    }
    let p = i / scales;
    let s = i % scales;
    let c = shape[1];
    let q = point(p);
    var taps: array<Tap, 6>;
    for (var pl = 0u; pl < 6u; pl++) {
        taps[pl] = tap(q, s * 6u + pl);
    }
    let o = p * scales * c + s * c;
    for (var ch = 0u; ch < c; ch++) {
        var prod = 1.0;
        for (var pl = 0u; pl < 6u; pl++) {
            prod *= value(taps[pl], ch);
        }
        out[o + ch] = prod;
    }
}
