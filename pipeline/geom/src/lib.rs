//! Rectangle geometry for grasp learning: the 5-parameter grasp rectangle, its corners,
//! angle arithmetic modulo π, exact and raster (GG-CNN-compatible) IoU, and the
//! rectangle-metric success rule. Pure computation: no I/O, no dependencies.
//!
//! # Conventions (fixed project-wide)
//!
//! * **Image frame**: `x` = column, pointing right; `y` = row, pointing **down**; units are
//!   pixels. Angles are radians in code.
//! * **Grasp rectangle** ([`GraspRect`]): centre (`x_px`, `y_px`); `width_px` = gripper
//!   opening, the side length along the opening/closing axis; `jaw_px` = finger-pad size,
//!   the side length across it; `theta_rad` = angle of the opening axis from the image `+x`
//!   axis, positive **counter-clockwise as seen on screen**. Because `y` points down,
//!   `θ = atan2(−Δy, Δx)`, and the opening-axis unit vector in (x, y-down) coordinates is
//!   `u = (cos θ, −sin θ)`; the jaw axis is `v = (sin θ, cos θ)`. A rectangle is symmetric
//!   under a half turn, so θ is only defined modulo π and is kept in `[−π/2, π/2)`
//!   ([`wrap_half_pi`]). This is the GG-CNN / `GR-ConvNet` convention.
//! * **Corners** ([`GraspRect::corners`]): `p_k = c + s_k·(width/2)·u + t_k·(jaw/2)·v` with
//!   `(s, t) = (−,−), (+,−), (+,+), (−,+)`. So `p0→p1` runs along the opening axis
//!   (`|p1−p0| = width`) and `p1→p2` along the jaw (`|p2−p1| = jaw`), as in the Cornell
//!   dataset's rectangle files, where the first edge gives the gripper-plate orientation.
//!   [`GraspRect::from_corners`] inverts this: θ from the `p0→p1` edge, width `|p1−p0|`,
//!   jaw `|p2−p1|`, centre the mean of the four points.
//!
//! # Exact versus raster IoU
//!
//! [`iou_exact`] is the area IoU of the two rectangles as continuous polygons: one convex
//! quad is clipped by the other (Sutherland–Hodgman) and the areas come from the shoelace
//! formula. It is what Shapely computes, without heap allocation.
//!
//! [`iou_raster`] reproduces how GG-CNN (`GraspRectangle.iou`) and `GR-ConvNet` score
//! grasps: each rectangle is rasterised the way `skimage.draw.polygon` does it, and the
//! IoU is `|A ∩ B| / |A ∪ B|` counted in pixels. A pixel `(row, col)` belongs to a polygon
//! when the point `(row, col)` (integer coordinates: the pixel centre in skimage's
//! convention) is inside the polygon **or on its boundary** (skimage's point-in-polygon
//! reports vertex/edge hits as nonzero, and `polygon` keeps every nonzero pixel). Pixels
//! with a negative row or column are never drawn; with `shape_hw = Some((h, w))` rows `≥ h`
//! and columns `≥ w` are dropped too (GG-CNN itself passes no shape).
//!
//! The two differ because of pixel quantisation:
//! * a rectangle of area `A` covers about `A` pixels, but the count fluctuates by roughly
//!   its perimeter's worth of boundary pixels, and the boundary is *closed*, so a rectangle
//!   with integer corners (Cornell files are rounded to integers) gets a full extra row
//!   and column: an axis-aligned `w×h` box with integer corners covers `(w+1)(h+1)`
//!   pixels. Two such boxes that merely touch share a line of pixels, so raster IoU > 0
//!   where exact IoU is 0;
//! * small rectangles (a few pixels across) can cover 0 pixels or a handful, so raster IoU
//!   jumps in steps and can be far from the exact value; for sides ≥ 40 px the two agree
//!   to a few hundredths;
//! * parts left of column 0 or above row 0 (or outside `shape_hw`) are cut off;
//! * a zero-area (degenerate) rectangle can still cover pixels lying exactly on it.
//!
//! GG-CNN's `iou` also returns 0 when the two angles differ by more than 30°; that gate is
//! not folded into either IoU here: use [`SuccessRule`] for the combined criterion.

mod angle;
mod bench;
mod exact;
mod raster;
mod rect;
mod rule;

pub use angle::{angle_diff_rad, wrap_half_pi};
pub use bench::bench_pairs;
pub use exact::iou_exact;
pub use raster::{iou_raster, iou_raster_corners};
pub use rect::GraspRect;
pub use rule::SuccessRule;
