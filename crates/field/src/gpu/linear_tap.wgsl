// `grid::linear_tap` (align_corners = True, clamped): u in [0, 1] at cell u (n - 1); the two
// cells, the second's weight, and whether u is strictly inside (only then does the value
// depend on u).
struct Axis {
    i0: u32,
    i1: u32,
    f: f32,
    inside: bool,
}

fn linear_tap(u: f32, n: u32) -> Axis {
    let hi = f32(n - 1u);
    let x = u * hi;
    if x <= 0.0 {
        return Axis(0u, 0u, 0.0, false);
    }
    if x >= hi {
        return Axis(n - 1u, n - 1u, 0.0, false);
    }
    let x0 = floor(x);
    let i = u32(x0);
    return Axis(i, i + 1u, x - x0, true);
}
