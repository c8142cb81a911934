//! 2-D affine maps of image coordinates and their action on grasp rectangles.

use grasp_geom::{GraspRect, wrap_half_pi};
use serde::{Deserialize, Serialize};

/// A 2-D affine map of image coordinates, from an input image to an output image:
///
/// ```text
/// x' = a·x + b·y + tx
/// y' = c·x + d·y + ty
/// ```
///
/// Coordinates follow the schema: `x` = column (right), `y` = row (**down**), pixels, with
/// pixel centres at integer coordinates (pixel `(0, 0)` covers `[−0.5, 0.5)²`). So an image of
/// width `W` spans `x ∈ [−0.5, W − 0.5)` and its centre is at `(W − 1) / 2`.
///
/// Maps compose with [`Affine2::then`]: `f.then(&g)` applies `f` first, then `g`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Affine2 {
    pub a: f64,
    pub b: f64,
    pub tx: f64,
    pub c: f64,
    pub d: f64,
    pub ty: f64,
}

impl Default for Affine2 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Affine2 {
    /// The identity map.
    pub const IDENTITY: Affine2 = Affine2 {
        a: 1.0,
        b: 0.0,
        tx: 0.0,
        c: 0.0,
        d: 1.0,
        ty: 0.0,
    };

    /// The map with these six coefficients.
    pub fn new(a: f64, b: f64, tx: f64, c: f64, d: f64, ty: f64) -> Self {
        Self { a, b, tx, c, d, ty }
    }

    /// Translation by `(dx, dy)` pixels.
    pub fn translate(dx: f64, dy: f64) -> Self {
        Self {
            tx: dx,
            ty: dy,
            ..Self::IDENTITY
        }
    }

    /// Uniform scale by `s` about the origin.
    pub fn scale(s: f64) -> Self {
        Self::scale_xy(s, s)
    }

    /// Scale by `sx` along x and `sy` along y about the origin (not a similarity unless
    /// `|sx| = |sy|`; see [`Affine2::map_rect`]).
    pub fn scale_xy(sx: f64, sy: f64) -> Self {
        Self {
            a: sx,
            d: sy,
            ..Self::IDENTITY
        }
    }

    /// Rotation by `alpha_rad` **counter-clockwise as seen on screen** about the origin. With
    /// y pointing down this is `x' = cos α·x + sin α·y`, `y' = −sin α·x + cos α·y`, so a
    /// grasp angle θ (same convention) becomes θ + α.
    pub fn rotate(alpha_rad: f64) -> Self {
        let (s, c) = alpha_rad.sin_cos();
        Self {
            a: c,
            b: s,
            tx: 0.0,
            c: -s,
            d: c,
            ty: 0.0,
        }
    }

    /// Rotation by `alpha_rad` (counter-clockwise on screen) about the point `p`.
    pub fn rotate_about(alpha_rad: f64, p: [f64; 2]) -> Self {
        Self::about(Self::rotate(alpha_rad), p)
    }

    /// Uniform scale by `s` about the point `p`.
    pub fn scale_about(s: f64, p: [f64; 2]) -> Self {
        Self::about(Self::scale(s), p)
    }

    /// `m` conjugated so that it acts about `p` instead of the origin.
    pub fn about(m: Affine2, p: [f64; 2]) -> Self {
        Self::translate(-p[0], -p[1])
            .then(&m)
            .then(&Self::translate(p[0], p[1]))
    }

    /// Horizontal flip (mirror left–right) of an image `width` pixels wide:
    /// `x' = (width − 1) − x`. Pixel columns map onto pixel columns exactly.
    pub fn flip_h(width: u32) -> Self {
        Self {
            a: -1.0,
            tx: f64::from(width) - 1.0,
            ..Self::IDENTITY
        }
    }

    /// Vertical flip (mirror top–bottom) of an image `height` pixels tall:
    /// `y' = (height − 1) − y`.
    pub fn flip_v(height: u32) -> Self {
        Self {
            d: -1.0,
            ty: f64::from(height) - 1.0,
            ..Self::IDENTITY
        }
    }

    /// Crop-and-resize: maps the input window of `window_px` = `[w, h]` pixels centred on
    /// `centre` onto the whole `out_size` = `[W, H]` image: the window's edges land on the
    /// output's edges (`centre.x − w/2 ↦ −0.5`, `centre.x + w/2 ↦ W − 0.5`). Uniform (a
    /// similarity) when `w / h = W / H`.
    pub fn crop_resize(centre: [f64; 2], window_px: [f64; 2], out_size: [u32; 2]) -> Self {
        let (ow, oh) = (f64::from(out_size[0]), f64::from(out_size[1]));
        Self::translate(-centre[0], -centre[1])
            .then(&Self::scale_xy(ow / window_px[0], oh / window_px[1]))
            .then(&Self::translate((ow - 1.0) / 2.0, (oh - 1.0) / 2.0))
    }

    /// `self` first, then `next`: the map `p ↦ next(self(p))`.
    #[must_use]
    pub fn then(&self, next: &Affine2) -> Affine2 {
        let (n, s) = (next, self);
        Affine2 {
            a: n.a * s.a + n.b * s.c,
            b: n.a * s.b + n.b * s.d,
            tx: n.a * s.tx + n.b * s.ty + n.tx,
            c: n.c * s.a + n.d * s.c,
            d: n.c * s.b + n.d * s.d,
            ty: n.c * s.tx + n.d * s.ty + n.ty,
        }
    }

    /// Determinant of the linear part: negative for maps that mirror.
    pub fn det(&self) -> f64 {
        self.a * self.d - self.b * self.c
    }

    /// The inverse map, or `None` when the linear part is singular or not finite.
    pub fn inverse(&self) -> Option<Affine2> {
        let det = self.det();
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (a, b, c, d) = (self.d / det, -self.b / det, -self.c / det, self.a / det);
        Some(Affine2 {
            a,
            b,
            tx: -(a * self.tx + b * self.ty),
            c,
            d,
            ty: -(c * self.tx + d * self.ty),
        })
    }

    /// Maps a point.
    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.a * p[0] + self.b * p[1] + self.tx,
            self.c * p[0] + self.d * p[1] + self.ty,
        ]
    }

    /// Maps a direction (the linear part only).
    #[inline]
    pub fn apply_vector(&self, v: [f64; 2]) -> [f64; 2] {
        [self.a * v[0] + self.b * v[1], self.c * v[0] + self.d * v[1]]
    }

    /// The mean linear scale factor, `√|det|` (the scale of a similarity).
    pub fn scale_factor(&self) -> f64 {
        self.det().abs().sqrt()
    }

    /// Whether the linear part is a similarity (rotation and/or mirror times a uniform scale)
    /// to within a relative tolerance `tol`.
    pub fn is_similarity(&self, tol: f64) -> bool {
        let s2 = self.det().abs();
        let (c0, c1) = ([self.a, self.c], [self.b, self.d]);
        let dot = c0[0] * c1[0] + c0[1] * c1[1];
        let n0 = c0[0] * c0[0] + c0[1] * c0[1];
        let n1 = c1[0] * c1[0] + c1[1] * c1[1];
        s2 > 0.0
            && (n0 - s2).abs() <= tol * s2
            && (n1 - s2).abs() <= tol * s2
            && dot.abs() <= tol * s2
    }

    /// The grasp rectangle in the output image.
    ///
    /// * centre: mapped by the affine;
    /// * θ: from the mapped opening axis `u' = L·(cos θ, −sin θ)` (`L` the linear part), as
    ///   `atan2(−u'_y, u'_x)` wrapped to `[−π/2, π/2)`: rotations add, mirrors negate, in the
    ///   schema's y-down, counter-clockwise-on-screen convention, with no special cases;
    /// * `width_px` scaled by `|u'|`, `jaw_px` by `|L·(sin θ, cos θ)|`.
    ///
    /// For a similarity (everything [`crate::TransformParams`] produces) the result is
    /// exactly the image of the rectangle: as sets, the mapped corners are the new
    /// rectangle's corners, in the order given by [`Affine2::corner_permutation`]. For other
    /// affines the image of a rectangle is a parallelogram and this is its closest
    /// rectangle with the same opening axis.
    pub fn map_rect(&self, r: &GraspRect) -> GraspRect {
        let [x, y] = self.apply([r.x_px, r.y_px]);
        if self.b == 0.0 && self.c == 0.0 && self.a.abs() == self.d.abs() {
            // Uniform scale with or without mirrors: exact (identity and double flips give
            // back the very same numbers). One mirror negates θ; two are a half turn.
            let s = self.a.abs();
            let theta = if (self.a > 0.0) == (self.d > 0.0) {
                r.theta_rad
            } else {
                -r.theta_rad
            };
            return GraspRect {
                x_px: x,
                y_px: y,
                width_px: r.width_px * s,
                jaw_px: r.jaw_px * s,
                theta_rad: wrap_half_pi(theta),
            };
        }
        let (s, c) = r.theta_rad.sin_cos();
        let u = self.apply_vector([c, -s]);
        let v = self.apply_vector([s, c]);
        let (su, sv) = if self.is_similarity(1e-12) {
            // |L·u| = |L·v| = √|det| for any θ: no θ-dependent rounding.
            let k = self.scale_factor();
            (k, k)
        } else {
            (u[0].hypot(u[1]), v[0].hypot(v[1]))
        };
        GraspRect {
            x_px: x,
            y_px: y,
            width_px: r.width_px * su,
            jaw_px: r.jaw_px * sv,
            theta_rad: wrap_half_pi((-u[1]).atan2(u[0])),
        }
    }

    /// How the corners of `r` map onto the corners of `self.map_rect(r)`, for a similarity:
    /// `self.apply(r.corners()[k]) == self.map_rect(r).corners()[perm[k]]`.
    ///
    /// Without a mirror (`det > 0`) the corner order is kept (`perm = [0, 1, 2, 3]`), or
    /// turned by a half (`[2, 3, 0, 1]`) when wrapping θ into `[−π/2, π/2)` reversed the
    /// opening axis. A mirror (`det < 0`) reverses the orientation: the mapped `p0→p1`
    /// opening edge is the new rectangle's `p3→p2` edge (`perm = [3, 2, 1, 0]`), or with
    /// the half turn `p1→p0` (`[1, 0, 3, 2]`). Either way the opening edges (`p0p1`, `p2p3`)
    /// map onto opening edges and the jaw edges onto jaw edges.
    pub fn corner_permutation(&self, r: &GraspRect) -> [usize; 4] {
        let (s, c) = r.theta_rad.sin_cos();
        let u = self.apply_vector([c, -s]);
        let mapped = self.map_rect(r);
        let (s2, c2) = mapped.theta_rad.sin_cos();
        let same_direction = u[0] * c2 + u[1] * (-s2) >= 0.0;
        match (self.det() > 0.0, same_direction) {
            (true, true) => [0, 1, 2, 3],
            (true, false) => [2, 3, 0, 1],
            (false, true) => [3, 2, 1, 0],
            (false, false) => [1, 0, 3, 2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(p: [f64; 2], q: [f64; 2]) -> bool {
        (p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9
    }

    #[test]
    fn rotation_is_counter_clockwise_on_screen() {
        // +x turned by +90° on screen points up the screen: −y.
        let r = Affine2::rotate(FRAC_PI_2);
        assert!(close(r.apply([1.0, 0.0]), [0.0, -1.0]));
        assert!(close(r.apply([0.0, 1.0]), [1.0, 0.0]));
        let g = GraspRect::new(10.0, 0.0, 8.0, 2.0, 0.3);
        let m = r.map_rect(&g);
        assert!((m.theta_rad - (0.3 + FRAC_PI_2 - std::f64::consts::PI)).abs() < 1e-12);
    }

    #[test]
    fn flips_map_pixel_grid_onto_itself_and_negate_theta() {
        let f = Affine2::flip_h(10);
        assert_eq!(f.apply([0.0, 3.0]), [9.0, 3.0]);
        assert_eq!(f.then(&f), Affine2::IDENTITY);
        let v = Affine2::flip_v(6);
        assert_eq!(v.apply([2.0, 5.0]), [2.0, 0.0]);
        let g = GraspRect::new(3.0, 2.0, 8.0, 2.0, 0.4);
        assert!((f.map_rect(&g).theta_rad + 0.4).abs() < 1e-12);
        assert!((v.map_rect(&g).theta_rad + 0.4).abs() < 1e-12);
    }

    #[test]
    fn crop_resize_maps_window_edges_to_image_edges() {
        let m = Affine2::crop_resize([100.0, 50.0], [40.0, 20.0], [224, 112]);
        assert!(close(m.apply([80.0, 40.0]), [-0.5, -0.5]));
        assert!(close(m.apply([120.0, 60.0]), [223.5, 111.5]));
        assert!(close(m.apply([100.0, 50.0]), [111.5, 55.5]));
        assert!(m.is_similarity(1e-12));
    }

    #[test]
    fn inverse_and_then() {
        let m = Affine2::rotate_about(0.7, [3.0, 4.0])
            .then(&Affine2::scale(1.7))
            .then(&Affine2::flip_h(31))
            .then(&Affine2::translate(2.0, -5.0));
        let inv = m.inverse().unwrap();
        let p = [12.5, -3.25];
        assert!(close(inv.apply(m.apply(p)), p));
        assert!(close(m.then(&inv).apply(p), p));
        assert!(Affine2::scale(0.0).inverse().is_none());
    }
}
