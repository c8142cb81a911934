//! The regression target: a grasp rectangle as normalised network outputs, the loss, and the
//! way back (with clipping to valid ranges).
//!
//! For a square input of side `S`: `x/S, y/S, width/S, jaw/S`, then the angle as `θ/(π/2)`
//! ([`AngleEncoding::Plain`], in `[−1, 1)`) or `(sin 2θ, cos 2θ)` ([`AngleEncoding::SinCos`]).
//! The loss is the mean over images and components of the squared error, the angle
//! component(s) multiplied by `angle_weight` (the reference's remedy for θ being neglected).

use std::f64::consts::FRAC_PI_2;

use candle_core::{Device, Tensor};
use grasp_geom::{GraspRect, wrap_half_pi};
use serde::{Deserialize, Serialize};

use crate::model::AngleEncoding;

/// The loss's definition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    pub encoding: AngleEncoding,
    /// Weight of the angle term(s) relative to x, y, width, jaw.
    pub angle_weight: f64,
}

/// Encodes a rectangle of a `size × size` input.
pub fn encode(r: &GraspRect, size: f64, enc: AngleEncoding) -> Vec<f32> {
    let mut v = vec![
        (r.x_px / size) as f32,
        (r.y_px / size) as f32,
        (r.width_px / size) as f32,
        (r.jaw_px / size) as f32,
    ];
    let t = wrap_half_pi(r.theta_rad);
    match enc {
        AngleEncoding::Plain => v.push((t / FRAC_PI_2) as f32),
        AngleEncoding::SinCos => {
            v.push((2.0 * t).sin() as f32);
            v.push((2.0 * t).cos() as f32);
        }
    }
    v
}

/// Decodes network outputs to a rectangle of a `size × size` input, clipped to valid ranges:
/// the centre inside the image (`[0, S − 1]`), width and jaw in `[0, 2S]`, θ wrapped into
/// `[−π/2, π/2)` (a rectangle's angle is only defined modulo π, so wrapping is the exact clip;
/// non-finite outputs become 0).
pub fn decode(out: &[f32], size: f64, enc: AngleEncoding) -> GraspRect {
    let f = |i: usize| {
        let v = f64::from(out[i]);
        if v.is_finite() { v } else { 0.0 }
    };
    let theta = match enc {
        AngleEncoding::Plain => f(4) * FRAC_PI_2,
        AngleEncoding::SinCos => f(4).atan2(f(5)) / 2.0,
    };
    GraspRect {
        x_px: (f(0) * size).clamp(0.0, size - 1.0),
        y_px: (f(1) * size).clamp(0.0, size - 1.0),
        width_px: (f(2) * size).clamp(0.0, 2.0 * size),
        jaw_px: (f(3) * size).clamp(0.0, 2.0 * size),
        theta_rad: wrap_half_pi(theta),
    }
}

/// Per-component loss weights.
pub fn weights(cfg: &LossConfig) -> Vec<f32> {
    let mut w = vec![1.0f32; 4];
    w.resize(cfg.encoding.outputs(), cfg.angle_weight as f32);
    w
}

/// `(loss, mse)`: the weighted objective (a differentiable scalar) and the unweighted mean
/// squared error, for outputs `(N, K)` and targets `(N, K)`.
pub fn loss(
    pred: &Tensor,
    target: &Tensor,
    cfg: &LossConfig,
) -> candle_core::Result<(Tensor, Tensor)> {
    let (_, k) = pred.dims2()?;
    let w = Tensor::from_vec(weights(cfg), (1, k), pred.device())?;
    let sq = (pred - target)?.sqr()?;
    let mse = sq.mean_all()?;
    let loss = sq.broadcast_mul(&w)?.mean_all()?;
    Ok((loss, mse))
}

/// A `(N, K)` target tensor from encoded rows.
pub fn target_tensor(rows: &[Vec<f32>], device: &Device) -> candle_core::Result<Tensor> {
    let k = rows.first().map_or(0, Vec::len);
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_vec(flat, (rows.len(), k), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_round_trip_both_encodings() {
        let r = GraspRect::new(100.0, 50.0, 40.0, 20.0, 1.2);
        for enc in [AngleEncoding::Plain, AngleEncoding::SinCos] {
            let back = decode(&encode(&r, 224.0, enc), 224.0, enc);
            assert!((back.x_px - r.x_px).abs() < 1e-4);
            assert!((back.y_px - r.y_px).abs() < 1e-4);
            assert!((back.width_px - r.width_px).abs() < 1e-4);
            assert!((back.jaw_px - r.jaw_px).abs() < 1e-4);
            assert!(grasp_geom::angle_diff_rad(back.theta_rad, r.theta_rad) < 1e-5);
        }
    }

    #[test]
    fn decode_clips() {
        let r = decode(&[-0.5, 1.5, 3.0, -1.0, 1.2], 100.0, AngleEncoding::Plain);
        assert_eq!(
            (r.x_px, r.y_px, r.width_px, r.jaw_px),
            (0.0, 99.0, 200.0, 0.0)
        );
        assert!((-FRAC_PI_2..FRAC_PI_2).contains(&r.theta_rad));
        // 1.2·90° = 108° is the same grasp as −72°.
        assert!((r.theta_rad.to_degrees() + 72.0).abs() < 1e-4);
        let r = decode(
            &[f32::NAN, 0.5, 0.1, 0.1, 0.0, 0.0],
            100.0,
            AngleEncoding::SinCos,
        );
        assert_eq!(r.x_px, 0.0);
        assert!(r.theta_rad.is_finite());
    }

    #[test]
    fn loss_weights_the_angle() {
        let cfg = LossConfig {
            encoding: AngleEncoding::Plain,
            angle_weight: 10.0,
        };
        let p = Tensor::new(&[[0.0f32, 0.0, 0.0, 0.0, 1.0]], &Device::Cpu).unwrap();
        let t = Tensor::zeros((1, 5), candle_core::DType::F32, &Device::Cpu).unwrap();
        let (l, m) = loss(&p, &t, &cfg).unwrap();
        assert!((l.to_scalar::<f32>().unwrap() - 2.0).abs() < 1e-6);
        assert!((m.to_scalar::<f32>().unwrap() - 0.2).abs() < 1e-6);
    }
}
