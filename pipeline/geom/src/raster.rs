//! GG-CNN-compatible raster IoU: both rectangles rasterised like `skimage.draw.polygon`,
//! pixels counted. Semantics re-implemented from the description in the crate docs.

use crate::rect::GraspRect;

/// A quad in skimage's terms: `rows[i]`, `cols[i]` are vertex `i`'s row (y) and column (x).
struct RasterQuad {
    rows: [f64; 4],
    cols: [f64; 4],
    /// Inclusive pixel bounding box that skimage scans (already clipped to ≥ 0 and to the
    /// shape); empty when `r_min > r_max` or `c_min > c_max`.
    r_min: i64,
    r_max: i64,
    c_min: i64,
    c_max: i64,
}

/// Tolerance skimage's point-in-polygon uses to report "on a vertex".
const VERTEX_EPS: f64 = 1e-12;

/// Slack (in rows) so that an edge whose end lies a hair off a row still bounds that row's
/// candidate columns (the exact test then decides).
const ROW_TOL: f64 = 1e-9;

impl RasterQuad {
    fn new(corners_xy: &[[f64; 2]; 4], shape_hw: Option<(usize, usize)>) -> Self {
        let cols = corners_xy.map(|p| p[0]);
        let rows = corners_xy.map(|p| p[1]);
        let min = |v: &[f64; 4]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = |v: &[f64; 4]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // skimage: lower bound int(max(0, min)) (truncation of a non-negative value, i.e.
        // floor), upper bound int(ceil(max)), then min(shape − 1, upper) when a shape is
        // given. `as i64` saturates, which only matters for absurd coordinates.
        let mut r_max = max(&rows).ceil() as i64;
        let mut c_max = max(&cols).ceil() as i64;
        if let Some((h, w)) = shape_hw {
            r_max = r_max.min(h as i64 - 1);
            c_max = c_max.min(w as i64 - 1);
        }
        Self {
            rows,
            cols,
            r_min: min(&rows).max(0.0) as i64,
            r_max,
            c_min: min(&cols).max(0.0) as i64,
            c_max,
        }
    }

    /// skimage's point-in-polygon test (O'Rourke's crossing test with vertex and edge
    /// detection), for the point (x = col, y = row); true for inside, on an edge or on a
    /// vertex, which is what `skimage.draw.polygon` keeps. The arithmetic follows the
    /// reference operation by operation so that boundary pixels (common with integer
    /// corners) are classified identically.
    fn contains(&self, col: f64, row: f64) -> bool {
        let (xp, yp) = (&self.cols, &self.rows);
        let mut x1 = xp[3] - col;
        let mut y1 = yp[3] - row;
        let (mut r_cross, mut l_cross) = (0u32, 0u32);
        for i in 0..4 {
            let x0 = xp[i] - col;
            let y0 = yp[i] - row;
            if -VERTEX_EPS < x0 && x0 < VERTEX_EPS && -VERTEX_EPS < y0 && y0 < VERTEX_EPS {
                return true; // vertex
            }
            if (y0 > 0.0) != (y1 > 0.0) && (x0 * y1 - x1 * y0) / (y1 - y0) > 0.0 {
                r_cross += 1;
            }
            if (y0 < 0.0) != (y1 < 0.0) && (x0 * y1 - x1 * y0) / (y1 - y0) < 0.0 {
                l_cross += 1;
            }
            x1 = x0;
            y1 = y0;
        }
        // Differing parities: on an edge. Otherwise odd: inside, even: outside.
        (r_cross & 1) != (l_cross & 1) || (r_cross & 1) == 1
    }

    /// The pixels of row `r` inside the quad, as an inclusive column range `(lo, hi)`, or
    /// `None`. A convex quad meets a row in one interval, so the analytic crossing range is
    /// computed first and only its ends are settled with the exact per-pixel test; interior
    /// pixels lie at least a pixel from the boundary and need no test.
    fn row_span(&self, r: i64) -> Option<(i64, i64)> {
        if r < self.r_min || r > self.r_max || self.c_min > self.c_max {
            return None;
        }
        let y = r as f64;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..4 {
            let j = (i + 1) % 4;
            let (py, qy, px, qx) = (self.rows[i], self.rows[j], self.cols[i], self.cols[j]);
            if y < py.min(qy) - ROW_TOL || y > py.max(qy) + ROW_TOL {
                continue;
            }
            if py == qy {
                lo = lo.min(px.min(qx));
                hi = hi.max(px.max(qx));
            } else {
                let t = ((y - py) / (qy - py)).clamp(0.0, 1.0);
                let x = px + t * (qx - px);
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if lo > hi {
            return None;
        }
        // Candidate columns: one pixel of margin beyond the analytic range on each side.
        let first = ((lo.floor() as i64).saturating_sub(1)).max(self.c_min);
        let last = ((hi.ceil() as i64).saturating_add(1)).min(self.c_max);
        let left = (first..=last).find(|&c| self.contains(c as f64, y))?;
        let right = (left..=last)
            .rev()
            .find(|&c| self.contains(c as f64, y))
            .unwrap_or(left);
        Some((left, right))
    }
}

/// Pixel counts `(|A ∩ B|, |A ∪ B|)` of two rasterised quads.
fn raster_counts(a: &RasterQuad, b: &RasterQuad) -> (u64, u64) {
    let len = |s: Option<(i64, i64)>| s.map_or(0, |(l, h)| (h - l) as u64 + 1);
    let count = |q: &RasterQuad| (q.r_min..=q.r_max).map(|r| len(q.row_span(r))).sum::<u64>();
    let (n_a, n_b) = (count(a), count(b));
    // Intersection: only rows (and columns) both scan boxes share.
    let mut n_ab = 0u64;
    if a.c_min.max(b.c_min) <= a.c_max.min(b.c_max) {
        for r in a.r_min.max(b.r_min)..=a.r_max.min(b.r_max) {
            if let (Some((la, ha)), Some((lb, hb))) = (a.row_span(r), b.row_span(r)) {
                let (l, h) = (la.max(lb), ha.min(hb));
                if l <= h {
                    n_ab += (h - l) as u64 + 1;
                }
            }
        }
    }
    (n_ab, n_a + n_b - n_ab)
}

/// GG-CNN-compatible IoU of two quads given by their corners `[x, y]` (x = column,
/// y = row), e.g. Cornell rectangle files as read (GG-CNN rounds those to integers).
/// Same rules as [`iou_raster`]; returns 0 if any coordinate is not finite.
pub fn iou_raster_corners(
    a: &[[f64; 2]; 4],
    b: &[[f64; 2]; 4],
    shape_hw: Option<(usize, usize)>,
) -> f64 {
    if !a.iter().chain(b).flatten().all(|v| v.is_finite()) {
        return 0.0;
    }
    let qa = RasterQuad::new(a, shape_hw);
    let qb = RasterQuad::new(b, shape_hw);
    // Scan boxes apart: no shared pixel, so 0 whatever the union (this also covers
    // rectangles entirely outside the image).
    if qa.r_min.max(qb.r_min) > qa.r_max.min(qb.r_max)
        || qa.c_min.max(qb.c_min) > qa.c_max.min(qb.c_max)
    {
        return 0.0;
    }
    let (inter, union) = raster_counts(&qa, &qb);
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// IoU in pixels, as GG-CNN's `GraspRectangle.iou` computes it but without its angle gate.
///
/// Each rectangle is rasterised like `skimage.draw.polygon(rows, cols, shape)`: pixel
/// `(r, c)` is in when the point `(r, c)` is inside the corner quad or on its boundary;
/// negative rows/columns are never drawn, and with `shape_hw = Some((h, w))` rows `≥ h` and
/// columns `≥ w` are dropped as well (GG-CNN passes no shape, i.e. `None`). The result is
/// `|A ∩ B| / |A ∪ B|` in pixels, 0 when the union is empty or the input is not finite.
/// Cost is proportional to the number of pixel rows the two rectangles span (a few
/// point-in-polygon tests per row), not to their area; no heap allocation. Pairs whose
/// pixel bounding boxes do not meet return at once. There is no cap on the size: a
/// finite but absurd rectangle (say 10¹² px tall) takes as long as its rows; pass
/// `shape_hw` to bound the work on untrusted input.
pub fn iou_raster(a: &GraspRect, b: &GraspRect, shape_hw: Option<(usize, usize)>) -> f64 {
    if !(a.is_finite() && b.is_finite()) {
        return 0.0;
    }
    iou_raster_corners(&a.corners(), &b.corners(), shape_hw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    /// Every pixel of the scan box tested individually: what skimage literally does.
    fn brute_counts(a: &RasterQuad, b: &RasterQuad) -> (u64, u64) {
        let (mut inter, mut union) = (0, 0);
        let r0 = a.r_min.min(b.r_min);
        let r1 = a.r_max.max(b.r_max);
        let c0 = a.c_min.min(b.c_min);
        let c1 = a.c_max.max(b.c_max);
        let in_box = |q: &RasterQuad, r: i64, c: i64| {
            (q.r_min..=q.r_max).contains(&r)
                && (q.c_min..=q.c_max).contains(&c)
                && q.contains(c as f64, r as f64)
        };
        for r in r0..=r1 {
            for c in c0..=c1 {
                let (ia, ib) = (in_box(a, r, c), in_box(b, r, c));
                inter += u64::from(ia && ib);
                union += u64::from(ia || ib);
            }
        }
        (inter, union)
    }

    fn quad(c: [[f64; 2]; 4]) -> RasterQuad {
        RasterQuad::new(&c, None)
    }

    #[test]
    fn integer_box_is_closed() {
        // Corners (0,0)–(4,2) in (x, y): columns 0..=4, rows 0..=2 → 15 pixels.
        let a = quad([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]]);
        let n: i64 = (0..=2)
            .map(|r| a.row_span(r).map_or(0, |(l, h)| h - l + 1))
            .sum();
        assert_eq!(n, 15);
        assert_eq!(a.row_span(3), None);
    }

    #[test]
    fn identical_is_one_and_disjoint_is_zero() {
        let a = GraspRect::new(30.0, 30.0, 20.0, 10.0, 0.3);
        assert_eq!(iou_raster(&a, &a, None), 1.0);
        let b = GraspRect::new(90.0, 30.0, 20.0, 10.0, 0.3);
        assert_eq!(iou_raster(&a, &b, None), 0.0);
    }

    #[test]
    fn touching_integer_boxes_share_a_column() {
        // Exact IoU is 0; the closed raster boxes share column 10: 11 of 2·121 − 11.
        let a = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let b = [[10.0, 0.0], [20.0, 0.0], [20.0, 10.0], [10.0, 10.0]];
        assert!((iou_raster_corners(&a, &b, None) - 11.0 / 231.0).abs() < 1e-15);
    }

    #[test]
    fn half_overlap_integer_boxes() {
        // 11×11 pixel boxes offset by 5 columns: 6·11 shared of 2·121 − 66.
        let a = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let b = [[5.0, 0.0], [15.0, 0.0], [15.0, 10.0], [5.0, 10.0]];
        assert!((iou_raster_corners(&a, &b, None) - 66.0 / 176.0).abs() < 1e-15);
    }

    #[test]
    fn negative_and_shape_clipping() {
        // Box over columns −5..=5, rows 0..=4; only columns 0..=5 are drawn.
        let a = [[-5.0, 0.0], [5.0, 0.0], [5.0, 4.0], [-5.0, 4.0]];
        let b = [[0.0, 0.0], [5.0, 0.0], [5.0, 4.0], [0.0, 4.0]];
        assert_eq!(iou_raster_corners(&a, &b, None), 1.0);
        // Shape (3, 4): rows 0..=2, columns 0..=3 only.
        let c = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let d = [[2.0, 0.0], [12.0, 0.0], [12.0, 10.0], [2.0, 10.0]];
        // Clipped: c → 3×4 = 12 pixels, d → columns 2..=3, 3×2 = 6 pixels.
        assert!((iou_raster_corners(&c, &d, Some((3, 4))) - 0.5).abs() < 1e-15);
        // Entirely outside the shape / image.
        let e = [[-9.0, -9.0], [-2.0, -9.0], [-2.0, -2.0], [-9.0, -2.0]];
        assert_eq!(iou_raster_corners(&e, &e, None), 0.0);
        assert_eq!(iou_raster_corners(&c, &c, Some((0, 0))), 0.0);
    }

    #[test]
    fn degenerate_segment_covers_its_pixels() {
        // Zero jaw: a horizontal segment along row 3 from column 2 to 6 → 5 pixels.
        let a = [[2.0, 3.0], [6.0, 3.0], [6.0, 3.0], [2.0, 3.0]];
        assert_eq!(iou_raster_corners(&a, &a, None), 1.0);
        let qa = quad(a);
        assert_eq!(qa.row_span(3), Some((2, 6)));
        assert_eq!(qa.row_span(2), None);
    }

    #[test]
    fn scanline_matches_brute_force() {
        // Deterministic sweep over float and integer corners, rotations and sizes,
        // including partly negative positions and shape clipping.
        let mut s = crate::bench::SplitMix64::new(7);
        for k in 0..3000 {
            let mut rect = || {
                let w = 0.5 + 40.0 * s.next_f64();
                let j = 0.5 + 20.0 * s.next_f64();
                let t = (s.next_f64() - 0.5) * 4.0;
                GraspRect::new(
                    -10.0 + 60.0 * s.next_f64(),
                    -10.0 + 60.0 * s.next_f64(),
                    w,
                    j,
                    t,
                )
            };
            let (ra, rb) = (rect(), rect());
            let (mut ca, mut cb) = (ra.corners(), rb.corners());
            if k % 3 == 0 {
                for p in ca.iter_mut().chain(cb.iter_mut()) {
                    *p = p.map(f64::round);
                }
            }
            if k % 7 == 0 {
                // Axis-aligned integer boxes: whole rows and columns on the boundary.
                ca = GraspRect::new(
                    20.0,
                    20.0,
                    10.0,
                    6.0,
                    if k % 2 == 0 { 0.0 } else { FRAC_PI_2 },
                )
                .corners();
                ca = ca.map(|p| p.map(f64::round));
            }
            let shape = if k % 5 == 0 { Some((30, 25)) } else { None };
            let (qa, qb) = (RasterQuad::new(&ca, shape), RasterQuad::new(&cb, shape));
            assert_eq!(
                raster_counts(&qa, &qb),
                brute_counts(&qa, &qb),
                "case {k}: {ca:?} {cb:?}"
            );
        }
    }
}
