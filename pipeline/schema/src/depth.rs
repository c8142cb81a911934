//! The lossless depth encoding of `scenes.depth_m`.

use crate::SchemaError;

/// Encodes a depth image (metres, row-major, `0.0` = invalid) as little-endian `float32` bytes.
/// Non-finite and negative values are invalid depth and are stored as `0.0`.
pub fn encode_depth_m(depth_m: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(depth_m.len() * 4);
    for &d in depth_m {
        let d = if d.is_finite() && d > 0.0 { d } else { 0.0 };
        out.extend_from_slice(&d.to_le_bytes());
    }
    out
}

/// Decodes `scenes.depth_m` bytes back into `width_px × height_px` metres.
pub fn decode_depth_m(
    bytes: &[u8],
    width_px: u32,
    height_px: u32,
) -> Result<Vec<f32>, SchemaError> {
    let n = width_px as usize * height_px as usize;
    if bytes.len() != n * 4 {
        return Err(SchemaError::DepthSize {
            len: bytes.len(),
            width_px,
            height_px,
        });
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_bit_exact_and_invalid_becomes_zero() {
        let depth = [0.5f32, 1.25, f32::NAN, -1.0, 0.0, 1e-7, f32::INFINITY, 3.0];
        let bytes = encode_depth_m(&depth);
        let back = decode_depth_m(&bytes, 4, 2).unwrap();
        assert_eq!(back, vec![0.5, 1.25, 0.0, 0.0, 0.0, 1e-7, 0.0, 3.0]);
        assert_eq!(back[5].to_bits(), 1e-7f32.to_bits());
    }

    #[test]
    fn wrong_size_is_an_error() {
        let err = decode_depth_m(&[0; 12], 2, 2).unwrap_err();
        assert!(err.to_string().contains("2×2"), "{err}");
    }
}
