// The 1-D depth grid on the device (`Grid1D`, issue 22): n cells x c channels, u in [0, 1]
// at cell u (n - 1), clamped, linear. `zshape` = [n, c, points]; `u` the points' values.

@group(0) @binding(0) var<storage, read> zshape: array<u32>;
@group(0) @binding(1) var<storage, read> u: array<f32>;

struct Tap {
    i0: u32,
    i1: u32,
    f: f32,
}

// `linear_tap`: the two cells and the second's weight.
fn ztap(u: f32) -> Tap {
    let n = zshape[0];
    let x = u * f32(n - 1u);
    if x <= 0.0 {
        return Tap(0u, 0u, 0.0);
    }
    if x >= f32(n - 1u) {
        return Tap(n - 1u, n - 1u, 0.0);
    }
    let i = u32(floor(x));
    return Tap(i, i + 1u, x - floor(x));
}

struct ZAt {
    ok: bool,
    c: u32,
    p: u32,
    t: Tap,
}

// One invocation per point; ids wrap into y past 65,535 workgroups of 64.
fn zlocate(gid: vec3<u32>) -> ZAt {
    var a: ZAt;
    a.p = gid.x + gid.y * 65535u * 64u;
    a.c = zshape[1];
    a.ok = a.p < zshape[2];
    if a.ok {
        a.t = ztap(u[a.p]);
    }
    return a;
}
