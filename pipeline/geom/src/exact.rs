//! Exact IoU of two rotated rectangles by convex polygon clipping.

use crate::rect::GraspRect;

type Pt = [f64; 2];

/// Vertex capacity of the clip buffers. In exact arithmetic clipping a convex quad by the
/// four half-planes of another gives at most 8 vertices (each half-plane adds at most one);
/// the slack absorbs rounding on near-degenerate input, where extra vertices all lie within
/// rounding error of a clip line (and are dropped if even this would overflow).
const CAP: usize = 12;

/// A fixed-capacity polygon on the stack: the hot path never allocates.
#[derive(Clone, Copy)]
struct Poly {
    pts: [Pt; CAP],
    len: usize,
}

impl Poly {
    const EMPTY: Self = Self {
        pts: [[0.0; 2]; CAP],
        len: 0,
    };

    #[inline]
    fn push(&mut self, p: Pt) {
        // Skip exact repeats (a vertex lying on the clip line is emitted twice).
        if self.len > 0 && self.pts[self.len - 1] == p {
            return;
        }
        if self.len < CAP {
            self.pts[self.len] = p;
            self.len += 1;
        }
    }
}

/// Twice the signed (shoelace) area of a polygon, as a fan from its first vertex. The
/// rectangles' own areas use this same formula, so a rectangle clipped by itself (which
/// returns its corners unchanged) gives an IoU of exactly 1.
#[inline]
fn area2(pts: &[Pt]) -> f64 {
    if pts.len() < 3 {
        return 0.0;
    }
    let o = pts[0];
    let mut acc = 0.0;
    for w in pts[1..].windows(2) {
        let (a, b) = (w[0], w[1]);
        acc += (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    }
    acc
}

/// Area of the intersection of two convex quads (any vertex order, either orientation).
/// `area2_b` is twice the signed area of `b`.
#[inline]
fn convex_quad_intersection_area(a: &[Pt; 4], b: &[Pt; 4], area2_b: f64) -> f64 {
    // Orientation of the clipper: its interior is on the left of each edge when area > 0.
    let orient = if area2_b > 0.0 { 1.0 } else { -1.0 };
    let mut cur = Poly::EMPTY;
    cur.pts[..4].copy_from_slice(a);
    cur.len = 4;
    let mut next = Poly::EMPTY;
    for i in 0..4 {
        let e0 = b[i];
        let e1 = b[(i + 1) % 4];
        let (ex, ey) = (e1[0] - e0[0], e1[1] - e0[1]);
        let side = |p: Pt| orient * (ex * (p[1] - e0[1]) - ey * (p[0] - e0[0]));
        next.len = 0;
        let mut prev = cur.pts[cur.len - 1];
        let mut s_prev = side(prev);
        for k in 0..cur.len {
            let p = cur.pts[k];
            let s = side(p);
            let (in_prev, in_cur) = (s_prev >= 0.0, s >= 0.0);
            if in_cur != in_prev {
                // One side value is ≥ 0 and the other < 0, so the denominator is nonzero
                // and t ∈ [0, 1].
                let t = s_prev / (s_prev - s);
                next.push([
                    prev[0] + t * (p[0] - prev[0]),
                    prev[1] + t * (p[1] - prev[1]),
                ]);
            }
            if in_cur {
                next.push(p);
            }
            prev = p;
            s_prev = s;
        }
        // Closing repeat (last vertex equal to the first).
        if next.len > 1 && next.pts[next.len - 1] == next.pts[0] {
            next.len -= 1;
        }
        if next.len < 3 {
            return 0.0;
        }
        std::mem::swap(&mut cur, &mut next);
    }
    (area2(&cur.pts[..cur.len]) / 2.0).abs()
}

/// Exact IoU (area of intersection over area of union) of two rotated rectangles.
///
/// One rectangle's corner quad is clipped by the other's four edges (Sutherland–Hodgman
/// on convex polygons, fixed-size stack buffers, no heap allocation) and the areas come
/// from the shoelace formula; pairs whose bounding circles do not meet are rejected before
/// any clipping. Returns a value in `[0, 1]`: 1 for identical rectangles, 0 when they do
/// not overlap, when the union has zero area (both degenerate), or when any parameter is
/// not finite. Never NaN.
pub fn iou_exact(a: &GraspRect, b: &GraspRect) -> f64 {
    if !(a.is_finite() && b.is_finite()) {
        return 0.0;
    }
    // Quick reject: the corners lie on a circle of radius ½·hypot(width, jaw) about the
    // centre. The 1e-9 relative slack keeps touching rectangles on the exact path.
    let ra = 0.5 * a.width_px.hypot(a.jaw_px);
    let rb = 0.5 * b.width_px.hypot(b.jaw_px);
    let (dx, dy) = (a.x_px - b.x_px, a.y_px - b.y_px);
    let reach = (ra + rb) * (1.0 + 1e-9);
    if dx * dx + dy * dy > reach * reach {
        return 0.0;
    }
    let ca = a.corners();
    let cb = b.corners();
    let area2_a = area2(&ca);
    let area2_b = area2(&cb);
    let (area_a, area_b) = ((area2_a / 2.0).abs(), (area2_b / 2.0).abs());
    let union_upper = area_a + area_b;
    // (Areas are finite and ≥ 0 here unless the corners overflowed, caught at the end.)
    if area_a == 0.0 || area_b == 0.0 {
        // A zero-area rectangle overlaps nothing with positive area.
        return 0.0;
    }
    let inter = convex_quad_intersection_area(&ca, &cb, area2_b)
        .min(area_a)
        .min(area_b);
    let union = union_upper - inter;
    let iou = inter / union;
    if iou.is_finite() {
        iou.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn r(x: f64, y: f64, w: f64, j: f64, t: f64) -> GraspRect {
        GraspRect::new(x, y, w, j, t)
    }

    #[test]
    fn identical_is_one() {
        for t in [0.0, 0.3, -1.2, FRAC_PI_4, -FRAC_PI_2] {
            let a = r(50.0, 60.0, 30.0, 12.0, t);
            assert_eq!(iou_exact(&a, &a), 1.0, "θ = {t}");
        }
    }

    #[test]
    fn half_overlap_axis_aligned_is_one_third() {
        // 10×10 boxes offset by 5 along x: intersection 50, union 150.
        let a = r(0.0, 0.0, 10.0, 10.0, 0.0);
        let b = r(5.0, 0.0, 10.0, 10.0, 0.0);
        assert!((iou_exact(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
        assert!((iou_exact(&b, &a) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn one_inside_another() {
        // 40×20 box containing a 10×5 box, tilted together: IoU = 50/800.
        let a = r(100.0, 100.0, 40.0, 20.0, 0.4);
        let b = r(100.0, 100.0, 10.0, 5.0, 0.4);
        assert!((iou_exact(&a, &b) - 50.0 / 800.0).abs() < 1e-12);
        assert!((iou_exact(&b, &a) - 50.0 / 800.0).abs() < 1e-12);
        // Small box off-centre but still inside, different angle: inter = small area.
        let c = r(105.0, 98.0, 6.0, 4.0, -0.9);
        assert!((iou_exact(&a, &c) - 24.0 / 800.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_is_zero() {
        let a = r(0.0, 0.0, 10.0, 10.0, 0.0);
        let b = r(10.5, 0.0, 10.0, 10.0, 0.0); // bounding circles overlap, boxes do not
        assert_eq!(iou_exact(&a, &b), 0.0);
        let c = r(1000.0, 0.0, 10.0, 10.0, 0.3); // quick-rejected
        assert_eq!(iou_exact(&a, &c), 0.0);
        let d = r(10.0, 0.0, 10.0, 10.0, 0.0); // touching along an edge
        assert_eq!(iou_exact(&a, &d), 0.0);
    }

    #[test]
    fn rotated_cross() {
        // w×h at 0° and at 90° about the same centre: intersection h×h (h < w),
        // union 2wh − h², so IoU = h / (2w − h). For 60×20: 400 / 2000 = 0.2.
        let a = r(80.0, 80.0, 60.0, 20.0, 0.0);
        let b = r(80.0, 80.0, 60.0, 20.0, FRAC_PI_2);
        assert!((iou_exact(&a, &b) - 0.2).abs() < 1e-12);
        // Same cross, both turned by 30°.
        let t = 30f64.to_radians();
        let a2 = r(80.0, 80.0, 60.0, 20.0, t);
        let b2 = r(80.0, 80.0, 60.0, 20.0, t + FRAC_PI_2);
        assert!((iou_exact(&a2, &b2) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn degenerate_and_non_finite() {
        let a = r(0.0, 0.0, 10.0, 0.0, 0.2);
        let b = r(0.0, 0.0, 10.0, 5.0, 0.2);
        assert_eq!(iou_exact(&a, &a), 0.0);
        assert_eq!(iou_exact(&a, &b), 0.0);
        let z = r(0.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(iou_exact(&z, &z), 0.0);
        let n = r(f64::NAN, 0.0, 10.0, 5.0, 0.0);
        assert_eq!(iou_exact(&n, &b), 0.0);
        let inf = GraspRect {
            width_px: f64::INFINITY,
            ..b
        };
        assert_eq!(iou_exact(&inf, &b), 0.0);
        let huge = GraspRect {
            width_px: 1e300,
            jaw_px: 1e300,
            ..b
        };
        let v = iou_exact(&huge, &b);
        assert!((0.0..=1.0).contains(&v));
    }

    #[test]
    fn negative_sides_same_rectangle() {
        let a = r(10.0, 10.0, 20.0, 8.0, 0.3);
        let b = GraspRect {
            width_px: -20.0,
            jaw_px: 8.0,
            ..a
        };
        assert!((iou_exact(&a, &b) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn clip_handles_shared_vertices_and_collinear_edges() {
        // Boxes sharing a corner and an edge line: exact inter 5×10 = 50, union 150.
        let a = r(0.0, 0.0, 10.0, 10.0, 0.0);
        let b = r(5.0, 0.0, 10.0, 10.0, FRAC_PI_2);
        assert!((iou_exact(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
        // Diamond inside a square touching its edges: inter = 50, union = 100.
        let s = r(0.0, 0.0, 10.0, 10.0, 0.0);
        let d = r(0.0, 0.0, 50f64.sqrt(), 50f64.sqrt(), FRAC_PI_4);
        assert!((iou_exact(&s, &d) - 0.5).abs() < 1e-12);
    }
}
