//! The dense grasp map ([`HeadKind::GraspMap`]): targets from every labelled rectangle of an
//! image (successes and failures), the loss, and the top-1 grasp.
//!
//! The map has one cell per [`MAP_STRIDE`] × [`MAP_STRIDE`] input pixels and five channels:
//! a grasp-quality logit, cos 2θ, sin 2θ, width / S and jaw / S (S the input side). Targets,
//! per image:
//! - **quality**: 1 in the cell of every successful rectangle's centre; 0 in the cell of every
//!   failed one (a success in the same cell wins); every other cell 0 with the small weight
//!   [`BACKGROUND_WEIGHT`] (most of an image holds no grasp). The loss is the weighted binary
//!   cross-entropy with logits, normalised by the weights' sum. A Monte-Carlo trial is a
//!   point sample of the grasp-success field, so failures are information, not noise: the
//!   regression head of the reference throws them away.
//! - **geometry** (cos 2θ, sin 2θ, width, jaw): taught on the cell of every successful
//!   rectangle and on its neighbours within [`GEOMETRY_RADIUS`] cells, each cell's target the
//!   mean of the successes around it weighted by a Gaussian of their distance (σ = one cell),
//!   its loss weight the largest of those weights. The top-1 grasp reads the geometry of the
//!   quality maximum, which need not be a labelled cell: taught only on labelled cells (the
//!   first version), the cells beside them held untrained widths, and a study's grasp map
//!   opened 17–43 px on tubes whose successful trials opened 45–100 px (`execute_map`: 50 of
//!   61 failures closed on nothing). A squared error, width and jaw weighted by
//!   [`SIZE_WEIGHT`]: as fractions of the input side they vary ~20× less than cos 2θ and
//!   sin 2θ, and unweighted the model learned their mean.
//!
//! The top-1 grasp is the cell of highest quality: its centre, θ = atan2(sin, cos) / 2, and
//! its width and jaw. Unlike a regressed mean of several valid grasps, it is always one of
//! the grasps the model rates, never an average of two.

use candle_core::{D, Device, Tensor};
use grasp_geom::{GraspRect, wrap_half_pi};

use crate::model::{MAP_CHANNELS, MAP_STRIDE};

/// Loss weight of cells that no rectangle labels.
pub const BACKGROUND_WEIGHT: f32 = 0.05;
/// Loss weight of the geometry terms relative to the quality term.
pub const GEOMETRY_WEIGHT: f32 = 1.0;
/// Cells (Chebyshev distance) around a success's cell that learn its geometry.
pub const GEOMETRY_RADIUS: i64 = 1;
/// Weight of the width and jaw squared errors relative to cos 2θ and sin 2θ.
pub const SIZE_WEIGHT: f32 = 10.0;

/// Targets of a batch, each `(N, H, W)` or `(4, N, H, W)` in the model's `(C, N, H, W)`
/// layout.
#[derive(Debug)]
pub struct MapTargets {
    pub quality: Tensor,
    pub quality_weight: Tensor,
    /// cos 2θ, sin 2θ, width / S, jaw / S.
    pub geometry: Tensor,
    /// Loss weight of each cell's geometry, in [0, 1]: 0 far from every success.
    pub geometry_mask: Tensor,
    /// Sum of `geometry_mask`.
    pub geometry_weight_sum: f64,
}

/// Side of the map of an input of side `size`.
pub fn map_side(size: u32) -> usize {
    size as usize / MAP_STRIDE
}

/// The cell of an input-pixel point, if on the map.
fn cell(x: f64, y: f64, side: usize) -> Option<(usize, usize)> {
    let (i, j) = (
        (x / MAP_STRIDE as f64).floor(),
        (y / MAP_STRIDE as f64).floor(),
    );
    (i >= 0.0 && j >= 0.0 && (i as usize) < side && (j as usize) < side)
        .then_some((i as usize, j as usize))
}

/// One image's target planes: quality, weight (side²), geometry (4 · side²), geometry weight
/// (side²).
fn image_targets(rects: &[(GraspRect, bool)], size: u32) -> [Vec<f32>; 4] {
    let side = map_side(size);
    let n = side * side;
    let s = f64::from(size);
    let stride = MAP_STRIDE as f64;
    let mut q = vec![0f32; n];
    let mut w = vec![BACKGROUND_WEIGHT; n];
    let mut geo = vec![0f64; 4 * n];
    let mut wsum = vec![0f64; n];
    let mut wmax = vec![0f64; n];
    for (r, ok) in rects {
        let Some((i, j)) = cell(r.x_px, r.y_px, side) else {
            continue;
        };
        let k = j * side + i;
        w[k] = 1.0;
        if !*ok {
            continue;
        }
        q[k] = 1.0;
        let t = wrap_half_pi(r.theta_rad);
        let g = [
            (2.0 * t).cos(),
            (2.0 * t).sin(),
            r.width_px / s,
            r.jaw_px / s,
        ];
        // The rectangle's centre in cell units, against each neighbour's centre.
        let (cx, cy) = (r.x_px / stride - 0.5, r.y_px / stride - 0.5);
        for dj in -GEOMETRY_RADIUS..=GEOMETRY_RADIUS {
            for di in -GEOMETRY_RADIUS..=GEOMETRY_RADIUS {
                let (ni, nj) = (i as i64 + di, j as i64 + dj);
                if ni < 0 || nj < 0 || ni >= side as i64 || nj >= side as i64 {
                    continue;
                }
                let d2 = (ni as f64 - cx).powi(2) + (nj as f64 - cy).powi(2);
                let a = (-0.5 * d2).exp();
                let nk = nj as usize * side + ni as usize;
                for (ch, v) in g.iter().enumerate() {
                    geo[ch * n + nk] += a * v;
                }
                wsum[nk] += a;
                wmax[nk] = wmax[nk].max(a);
            }
        }
    }
    let mut mask = vec![0f32; n];
    let mut g = vec![0f32; 4 * n];
    for k in 0..n {
        if wsum[k] > 0.0 {
            mask[k] = wmax[k] as f32;
            for ch in 0..4 {
                g[ch * n + k] = (geo[ch * n + k] / wsum[k]) as f32;
            }
        }
    }
    [q, w, g, mask]
}

/// The targets of a batch of images (each with every labelled rectangle in input pixels and
/// whether it succeeded).
pub fn targets(
    images: &[Vec<(GraspRect, bool)>],
    size: u32,
    device: &Device,
) -> candle_core::Result<MapTargets> {
    let side = map_side(size);
    let n_img = images.len();
    let plane = side * side;
    let mut q = Vec::with_capacity(n_img * plane);
    let mut w = Vec::with_capacity(n_img * plane);
    let mut m = Vec::with_capacity(n_img * plane);
    let mut g = vec![0f32; 4 * n_img * plane];
    let mut geometry_weight_sum = 0.0;
    for (b, rects) in images.iter().enumerate() {
        let [iq, iw, ig, im] = image_targets(rects, size);
        geometry_weight_sum += im.iter().map(|&v| f64::from(v)).sum::<f64>();
        q.extend(iq);
        w.extend(iw);
        m.extend(im);
        for ch in 0..4 {
            let dst = (ch * n_img + b) * plane;
            g[dst..dst + plane].copy_from_slice(&ig[ch * plane..(ch + 1) * plane]);
        }
    }
    Ok(MapTargets {
        quality: Tensor::from_vec(q, (n_img, side, side), device)?,
        quality_weight: Tensor::from_vec(w, (n_img, side, side), device)?,
        geometry: Tensor::from_vec(g, (4, n_img, side, side), device)?,
        geometry_mask: Tensor::from_vec(m, (n_img, side, side), device)?,
        geometry_weight_sum,
    })
}

/// `(loss, geometry mse)` of a map `(5, N, H, W)` against its targets.
pub fn loss(out: &Tensor, t: &MapTargets) -> candle_core::Result<(Tensor, Tensor)> {
    let logit = out.get(0)?;
    // BCE with logits: softplus(z) − t·z, softplus(z) = max(z, 0) + ln(1 + e^−|z|).
    let softplus = (logit.relu()? + (logit.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    let bce = (softplus - (&t.quality * &logit)?)?;
    let wsum = t.quality_weight.sum_all()?;
    let q_loss = (bce * &t.quality_weight)?.sum_all()?.broadcast_div(&wsum)?;
    let geo = out.narrow(0, 1, MAP_CHANNELS - 1)?;
    let channel_weight = Tensor::new(&[1f32, 1.0, SIZE_WEIGHT, SIZE_WEIGHT], out.device())?
        .reshape((MAP_CHANNELS - 1, 1, 1, 1))?;
    let diff = (geo - &t.geometry)?
        .sqr()?
        .broadcast_mul(&t.geometry_mask.unsqueeze(0)?)?
        .broadcast_mul(&channel_weight)?;
    let denom = t.geometry_weight_sum.max(1.0) * (MAP_CHANNELS - 1) as f64;
    let mse = (diff.sum_all()? / denom)?;
    let loss = (q_loss + (&mse * f64::from(GEOMETRY_WEIGHT))?)?;
    Ok((loss, mse))
}

/// The top-1 grasp of each image of a map `(5, N, H, W)` for an input of side `size`, and its
/// quality (sigmoid of the logit).
pub fn decode(out: &Tensor, size: u32) -> candle_core::Result<Vec<(GraspRect, f64)>> {
    let (c, n, h, w) = out.dims4()?;
    if c != MAP_CHANNELS {
        candle_core::bail!("a grasp map has {MAP_CHANNELS} channels, got {c}");
    }
    let flat = out.reshape((c, n, h * w))?;
    let best = flat.get(0)?.argmax(D::Minus1)?.to_vec1::<u32>()?;
    let data = flat.to_vec3::<f32>()?;
    let s = f64::from(size);
    let mut rects = Vec::with_capacity(n);
    for (b, &k) in best.iter().enumerate() {
        let k = k as usize;
        let v = |ch: usize| {
            let x = f64::from(data[ch][b][k]);
            if x.is_finite() { x } else { 0.0 }
        };
        let (i, j) = (k % w, k / w);
        let q = 1.0 / (1.0 + (-v(0)).exp());
        rects.push((
            GraspRect {
                x_px: (i as f64 + 0.5) * MAP_STRIDE as f64,
                y_px: (j as f64 + 0.5) * MAP_STRIDE as f64,
                // At least a pixel: a rectangle is drawn and scored, never a point.
                width_px: (v(3) * s).clamp(1.0, 2.0 * s),
                jaw_px: (v(4) * s).clamp(1.0, 2.0 * s),
                theta_rad: wrap_half_pi(v(2).atan2(v(1)) / 2.0),
            },
            q,
        ));
    }
    Ok(rects)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cells holding a successful rectangle's centre.
    fn success_cells(t: &MapTargets) -> usize {
        let q = t.quality.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        q.iter().filter(|&&v| v > 0.0).count()
    }

    #[test]
    fn targets_mark_successes_failures_and_background() {
        let s = 32u32;
        let ok = GraspRect::new(5.0, 9.0, 8.0, 4.0, 0.3);
        let bad = GraspRect::new(20.0, 20.0, 8.0, 4.0, -1.0);
        let both = GraspRect::new(21.0, 22.0, 16.0, 4.0, 1.0);
        let t = targets(
            &[
                vec![(ok, true), (bad, false)],
                vec![(bad, false), (both, true)],
            ],
            s,
            &Device::Cpu,
        )
        .unwrap();
        assert_eq!(success_cells(&t), 2);
        let q = t.quality.to_vec3::<f32>().unwrap();
        let w = t.quality_weight.to_vec3::<f32>().unwrap();
        // (5, 9) → cell (1, 2); (20, 20) and (21, 22) → cell (5, 5).
        assert_eq!((q[0][2][1], w[0][2][1]), (1.0, 1.0));
        assert_eq!((q[0][5][5], w[0][5][5]), (0.0, 1.0));
        assert_eq!(
            (q[1][5][5], w[1][5][5]),
            (1.0, 1.0),
            "a success wins its cell"
        );
        assert_eq!((q[0][0][0], w[0][0][0]), (0.0, BACKGROUND_WEIGHT));
        let g = t
            .geometry
            .reshape((8, 8, 8))
            .unwrap()
            .to_vec3::<f32>()
            .unwrap();
        // Channel-major: geometry[ch · N + b].
        assert!((g[0][2][1] - (0.6f32).cos()).abs() < 1e-6);
        assert!((g[2][2][1] - (0.6f32).sin()).abs() < 1e-6);
        assert!((g[4][2][1] - 8.0 / 32.0).abs() < 1e-6);
        assert!((g[7][5][5] - 4.0 / 32.0).abs() < 1e-6);
        assert_eq!(g[4][5][5], 0.0, "failures have no geometry target");
    }

    /// The cells around a success learn its geometry with a weight that falls with distance;
    /// two successes' shared neighbour gets their weighted mean; cells farther than
    /// [`GEOMETRY_RADIUS`] none.
    #[test]
    fn geometry_spreads_to_the_neighbours_of_a_success() {
        let s = 32u32;
        // Centre of cell (2, 2) and of cell (4, 2).
        let a = GraspRect::new(10.0, 10.0, 8.0, 4.0, 0.0);
        let b = GraspRect::new(18.0, 10.0, 16.0, 4.0, 0.0);
        let t = targets(&[vec![(a, true), (b, true)]], s, &Device::Cpu).unwrap();
        assert_eq!(success_cells(&t), 2);
        let m = t.geometry_mask.to_vec3::<f32>().unwrap();
        let g = t
            .geometry
            .reshape((4, 8, 8))
            .unwrap()
            .to_vec3::<f32>()
            .unwrap();
        assert_eq!(m[0][2][2], 1.0);
        assert!((m[0][2][1] - (-0.5f32).exp()).abs() < 1e-6);
        assert!((m[0][1][1] - (-1.0f32).exp()).abs() < 1e-6);
        assert_eq!(m[0][2][6], 0.0);
        assert_eq!(m[0][5][2], 0.0);
        assert!(
            (g[2][2][2] - 8.0 / 32.0).abs() < 1e-6,
            "a's own cell: a only"
        );
        assert!((g[2][2][1] - 8.0 / 32.0).abs() < 1e-6);
        // Cell (3, 2) sits one cell from each: the plain mean.
        assert!((g[2][2][3] - 12.0 / 32.0).abs() < 1e-6);
        assert!(
            (t.geometry_weight_sum - f64::from(m[0].iter().flatten().sum::<f32>())).abs() < 1e-6
        );
    }

    /// A width error costs [`SIZE_WEIGHT`] times an angle-channel error of the same size.
    #[test]
    fn width_errors_weigh_more_than_angle_errors() {
        let t = targets(
            &[vec![(GraspRect::new(6.0, 6.0, 4.0, 2.0, 0.0), true)]],
            16,
            &Device::Cpu,
        )
        .unwrap();
        let exact = |bump: Option<usize>| {
            let mut d = vec![0f32; 16];
            let mut g = vec![0f32; 4 * 16];
            g[..16].fill(1.0);
            g[32..48].fill(0.25);
            g[48..].fill(0.125);
            if let Some(ch) = bump {
                for v in &mut g[ch * 16..(ch + 1) * 16] {
                    *v += 0.1;
                }
            }
            d.extend(g);
            let out = Tensor::from_vec(d, (MAP_CHANNELS, 1, 4, 4), &Device::Cpu).unwrap();
            loss(&out, &t).unwrap().1.to_scalar::<f32>().unwrap()
        };
        assert!(exact(None) < 1e-10);
        let (angle, width) = (exact(Some(1)), exact(Some(2)));
        assert!(
            (width / angle - SIZE_WEIGHT).abs() < 1e-3,
            "{angle} {width}"
        );
    }

    #[test]
    fn decode_takes_the_quality_maximum() {
        let (n, side) = (2usize, 4usize);
        let mut data = vec![0f32; MAP_CHANNELS * n * side * side];
        let at = |ch: usize, b: usize, j: usize, i: usize| ((ch * n + b) * side + j) * side + i;
        data[at(0, 0, 1, 2)] = 3.0;
        let theta = -1.2f64;
        data[at(1, 0, 1, 2)] = (2.0 * theta).cos() as f32;
        data[at(2, 0, 1, 2)] = (2.0 * theta).sin() as f32;
        data[at(3, 0, 1, 2)] = 0.25;
        data[at(4, 0, 1, 2)] = 0.125;
        data[at(0, 1, 3, 0)] = 1.0;
        let out = Tensor::from_vec(data, (MAP_CHANNELS, n, side, side), &Device::Cpu).unwrap();
        let r = decode(&out, 16).unwrap();
        let (g, q) = r[0];
        assert_eq!((g.x_px, g.y_px), (10.0, 6.0));
        assert!((g.theta_rad - theta).abs() < 1e-6);
        assert!((g.width_px - 4.0).abs() < 1e-6 && (g.jaw_px - 2.0).abs() < 1e-6);
        assert!((q - 1.0 / (1.0 + (-3.0f64).exp())).abs() < 1e-6);
        assert_eq!((r[1].0.x_px, r[1].0.y_px), (2.0, 14.0));
    }

    #[test]
    fn loss_falls_when_the_map_fits_its_targets() {
        let s = 16u32;
        let rects = vec![(GraspRect::new(6.0, 6.0, 4.0, 2.0, 0.5), true)];
        let t = targets(&[rects], s, &Device::Cpu).unwrap();
        let zeros = Tensor::zeros(
            (MAP_CHANNELS, 1, 4, 4),
            candle_core::DType::F32,
            &Device::Cpu,
        )
        .unwrap();
        let (l0, _) = loss(&zeros, &t).unwrap();
        // A map that says "grasp here" in the positive cell and "no grasp" elsewhere, with the
        // right geometry.
        let mut d = vec![-6f32; 16];
        d[5] = 6.0;
        // Every cell the right geometry: the success's neighbours learn it too.
        let mut g = vec![0f32; 4 * 16];
        g[..16].fill(1.0f32.cos());
        g[16..32].fill(1.0f32.sin());
        g[32..48].fill(0.25);
        g[48..].fill(0.125);
        d.extend(g);
        let good = Tensor::from_vec(d, (MAP_CHANNELS, 1, 4, 4), &Device::Cpu).unwrap();
        let (l1, mse) = loss(&good, &t).unwrap();
        let (l0, l1) = (
            l0.to_scalar::<f32>().unwrap(),
            l1.to_scalar::<f32>().unwrap(),
        );
        assert!(mse.to_scalar::<f32>().unwrap() < 1e-10);
        assert!(l1 < 0.01 && l0 > 0.5, "{l0} → {l1}");
    }
}
