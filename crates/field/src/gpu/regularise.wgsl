// Stage 1's L_reg on the device (uf_align `DepthField::regularise`): its gradient added into
// a resident gradient, its value summed into loss[slot] (binding 3, uf_gpu::workgroup_sum). q = [n, c, bins, w as f32 bits, slot]; w is the term's weight already
// divided by its normaliser. `l2`: w v^2 over the n values. `tv`: w (v[b + 1] - v[b])^2 over
// the (bins - 1) x c neighbouring pairs of a depth grid (bins x c, bin-major).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> v: array<f32>;
@group(0) @binding(2) var<storage, read_write> dv: array<f32>;

@compute @workgroup_size(64)
fn l2(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = gid.x + gid.y * 65535u * 64u;
    let w = bitcast<f32>(q[3]);
    var x = 0.0;
    if i < q[0] {
        let a = v[i];
        dv[i] += 2.0 * w * a;
        x = w * a * a;
    }
    grad_sum(lid, x, q[4]);
}

@compute @workgroup_size(64)
fn tv(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = gid.x + gid.y * 65535u * 64u;
    let c = q[1];
    let bins = q[2];
    let w = bitcast<f32>(q[3]);
    var x = 0.0;
    if i < q[0] {
        let bin = i / c;
        var g = 0.0;
        // The pair (bin - 1, bin) is counted once, at its upper element.
        if bin > 0u {
            let d = v[i] - v[i - c];
            g += 2.0 * w * d;
            x = w * d * d;
        }
        if bin + 1u < bins {
            g -= 2.0 * w * (v[i + c] - v[i]);
        }
        dv[i] += g;
    }
    grad_sum(lid, x, q[4]);
}
