//! PNG encoding of frames: RGB, the instance mask, and a colour-mapped depth for people.

/// 8-bit RGB PNG bytes (fast compression: images are re-encoded downstream anyway).
pub fn png_rgb(width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
    png_bytes(width, height, png::ColorType::Rgb, rgb)
}

/// 8-bit grey PNG bytes.
pub fn png_gray(width: u32, height: u32, grey: &[u8]) -> Vec<u8> {
    png_bytes(width, height, png::ColorType::Grayscale, grey)
}

fn png_bytes(width: u32, height: u32, color: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(data).expect("in-memory PNG data");
    }
    out
}

/// Depth as a colour map (near = warm, far = cool; invalid = black) between the 2nd and 98th
/// percentile of the valid depths, as RGB bytes.
pub fn depth_colormap(depth_m: &[f32]) -> Vec<u8> {
    let mut valid: Vec<f32> = depth_m.iter().copied().filter(|d| *d > 0.0).collect();
    if valid.is_empty() {
        return vec![0; depth_m.len() * 3];
    }
    valid.sort_by(f32::total_cmp);
    let lo = valid[valid.len() / 50];
    let hi = valid[valid.len() * 49 / 50].max(lo + 1e-6);
    let mut out = Vec::with_capacity(depth_m.len() * 3);
    for &d in depth_m {
        if d <= 0.0 {
            out.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let t = ((d - lo) / (hi - lo)).clamp(0.0, 1.0);
        // A simple perceptual-ish ramp: yellow → red → purple → blue.
        let stops = [
            [253.0, 231.0, 37.0],
            [240.0, 96.0, 50.0],
            [150.0, 30.0, 120.0],
            [40.0, 40.0, 150.0],
        ];
        let x = t * 3.0;
        let k = (x as usize).min(2);
        let f = x - k as f32;
        for (a, b) in stops[k].iter().zip(&stops[k + 1]) {
            out.push((a * (1.0 - f) + b * f) as u8);
        }
    }
    out
}
