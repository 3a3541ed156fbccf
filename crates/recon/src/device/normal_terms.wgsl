// Stage 2's normal terms on a resident render (`normals::normal_terms_into`): 2DGS normal
// consistency, per pixel alpha (1 - n_r . N(e)) / N with e the expected depth (depth sum /
// alpha, where alpha > 0.05), N(e) the camera-facing world normal of e from its 4-neighbour
// stencil (`depth_normals`), alpha held constant; and, where the target has a prior normal
// N_a (the aligned depth's) with confidence c, the rendered-normal prior c (1 - n_r . N_a) / N
// and the depth-normal prior c (1 - N(e) . N_a) / N. Writes the rendered-normal gradient into
// dmaps, the stencil's tangent gradients (dL/dtx, dL/dty, 6 words per pixel) for
// `normal_back`, and the loss into word 2 of loss slot params[2]. params: width, height,
// slot, the consistency weight (bits), the camera-to-world rotation (row-major bits), the
// two prior weights (bits). `prior`: 4 words per pixel (N_a, 1 where it has one).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> rays: array<f32>;
@group(0) @binding(3) var<storage, read_write> dmaps: array<f32>;
@group(0) @binding(4) var<storage, read_write> tangents: array<f32>;
@group(0) @binding(6) var<storage, read> prior: array<f32>;
@group(0) @binding(7) var<storage, read> conf: array<f32>;

fn ray(i: u32) -> vec3<f32> {
    return vec3<f32>(rays[3u * i], rays[3u * i + 1u], rays[3u * i + 2u]);
}

fn expected(i: u32, n: u32) -> f32 {
    let a = maps[3u * n + i];
    return select(0.0, maps[4u * n + i] / a, a > 0.05);
}

fn rot() -> mat3x3<f32> {
    let r = array<f32, 9>(
        bitcast<f32>(params[4]), bitcast<f32>(params[5]), bitcast<f32>(params[6]),
        bitcast<f32>(params[7]), bitcast<f32>(params[8]), bitcast<f32>(params[9]),
        bitcast<f32>(params[10]), bitcast<f32>(params[11]), bitcast<f32>(params[12])
    );
    return mat3x3<f32>(r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = gid.x + gid.y * nw.x * 64u;
    let w = params[0];
    let h = params[1];
    let n = w * h;
    var loss = 0.0;
    if i < n {
        var dtx = vec3<f32>(0.0);
        var dty = vec3<f32>(0.0);
        var gn = vec3<f32>(0.0);
        let x = i % w;
        let y = i / w;
        let inner = x > 0u && y > 0u && x + 1u < w && y + 1u < h;
        let nr = vec3<f32>(maps[6u * n + 3u * i], maps[6u * n + 3u * i + 1u], maps[6u * n + 3u * i + 2u]);
        let k = 1.0 / f32(n);
        let wr = bitcast<f32>(params[13]);
        let wd = bitcast<f32>(params[14]);
        var has_prior = false;
        var na = vec3<f32>(0.0);
        var c = 0.0;
        if wr + wd > 0.0 && prior[4u * i + 3u] > 0.0 {
            has_prior = true;
            na = vec3<f32>(prior[4u * i], prior[4u * i + 1u], prior[4u * i + 2u]);
            c = conf[i] * k;
            loss += c * wr * (1.0 - dot(nr, na));
            gn -= na * (c * wr);
        }
        if inner {
            let el = expected(i - 1u, n);
            let er = expected(i + 1u, n);
            let eu = expected(i - w, n);
            let ed = expected(i + w, n);
            if el > 0.0 && er > 0.0 && eu > 0.0 && ed > 0.0 {
                let tx = ray(i + 1u) * er - ray(i - 1u) * el;
                let ty = ray(i + w) * ed - ray(i - w) * eu;
                let cr = cross(tx, ty);
                let l = length(cr);
                if l > 1e-12 {
                    let v = cr / l;
                    let r = rot();
                    let ndw = -(r * v);
                    let a = maps[3u * n + i] * k * bitcast<f32>(params[3]);
                    loss += a * (1.0 - dot(nr, ndw));
                    gn -= ndw * a;
                    var g_nd = -nr * a;
                    if has_prior {
                        loss += c * wd * (1.0 - dot(ndw, na));
                        g_nd -= na * (c * wd);
                    }
                    // The world, camera-facing normal is -R v: the camera-frame cross-product
                    // normal's gradient is -R^T of it, then through the normalisation and the
                    // cross product.
                    let g_cam = -(transpose(r) * g_nd);
                    if any(g_cam != vec3<f32>(0.0)) {
                        let dc = (g_cam - v * dot(v, g_cam)) / l;
                        dtx = cross(ty, dc);
                        dty = cross(dc, tx);
                    }
                }
            }
        }
        dmaps[6u * n + 3u * i] = gn.x;
        dmaps[6u * n + 3u * i + 1u] = gn.y;
        dmaps[6u * n + 3u * i + 2u] = gn.z;
        tangents[6u * i] = dtx.x;
        tangents[6u * i + 1u] = dtx.y;
        tangents[6u * i + 2u] = dtx.z;
        tangents[6u * i + 3u] = dty.x;
        tangents[6u * i + 4u] = dty.y;
        tangents[6u * i + 5u] = dty.z;
    }
    slots_sum(li, loss, 4u * params[2] + 2u);
}
