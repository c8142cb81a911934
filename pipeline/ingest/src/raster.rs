//! Image and depth file helpers shared by the readers.

use std::fs;
use std::io::Cursor;
use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageFormat};

use crate::{Background, ColorSpace, IngestError, IngestOptions, color};

/// Reads a whole file.
pub(crate) fn read(path: &Path) -> Result<Vec<u8>, IngestError> {
    fs::read(path).map_err(|e| IngestError::io(path, e))
}

/// A PNG file: its original bytes and the decoded image.
pub(crate) struct Png {
    pub bytes: Vec<u8>,
    pub image: DynamicImage,
}

impl Png {
    pub fn width(&self) -> u32 {
        self.image.width()
    }
    pub fn height(&self) -> u32 {
        self.image.height()
    }
    /// Whether the file is an 8-bit greyscale PNG (IHDR bit depth 8, colour type 0).
    pub fn is_grey8(&self) -> bool {
        png_header(&self.bytes).is_some_and(|(depth, kind)| depth == 8 && kind == 0)
    }
}

/// Reads and fully decodes a PNG (a corrupt file is an error naming it).
pub(crate) fn read_png(path: &Path) -> Result<Png, IngestError> {
    let bytes = read(path)?;
    let image =
        image::load_from_memory_with_format(&bytes, ImageFormat::Png).map_err(|source| {
            IngestError::Image {
                path: path.to_path_buf(),
                error: source,
            }
        })?;
    Ok(Png { bytes, image })
}

/// (bit depth, colour type) from a PNG's IHDR chunk.
fn png_header(bytes: &[u8]) -> Option<(u8, u8)> {
    const SIG: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    if bytes.len() < 29 || bytes[..8] != SIG || &bytes[12..16] != b"IHDR" {
        return None;
    }
    Some((bytes[24], bytes[25]))
}

fn encode(
    path: &Path,
    w: u32,
    h: u32,
    data: &[u8],
    kind: ExtendedColorType,
) -> Result<Vec<u8>, IngestError> {
    let mut out = Vec::new();
    PngEncoder::new(Cursor::new(&mut out))
        .write_image(data, w, h, kind)
        .map_err(|source| IngestError::Image {
            path: path.to_path_buf(),
            error: source,
        })?;
    Ok(out)
}

/// Encodes interleaved RGB8 pixels as PNG (`path` names the source in errors).
pub(crate) fn encode_rgb8(
    path: &Path,
    w: u32,
    h: u32,
    data: &[u8],
) -> Result<Vec<u8>, IngestError> {
    encode(path, w, h, data, ExtendedColorType::Rgb8)
}

/// Encodes 8-bit grey pixels as PNG.
pub(crate) fn encode_l8(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<Vec<u8>, IngestError> {
    encode(path, w, h, data, ExtendedColorType::L8)
}

/// Checks that an image has the expected size.
pub(crate) fn check_size(
    path: &Path,
    what: &str,
    got: (u32, u32),
    want: (u32, u32),
) -> Result<(), IngestError> {
    if got == want {
        Ok(())
    } else {
        Err(IngestError::invalid(
            path,
            format!(
                "{what} is {}×{} but the rgb image is {}×{}",
                got.0, got.1, want.0, want.1
            ),
        ))
    }
}

/// A boolean foreground mask (row-major, true = object).
pub(crate) type Fg = Vec<bool>;

/// An object mask from a mask PNG: non-zero (in any channel) = object. Returns the mask and
/// the PNG bytes to store: the original ones when the file is already 8-bit grey, else a
/// re-encoded 8-bit grey PNG (0 / 255).
pub(crate) fn mask_from_png(path: &Path, png: Png) -> Result<(Fg, Vec<u8>), IngestError> {
    let (w, h) = (png.width(), png.height());
    let fg: Fg = match &png.image {
        DynamicImage::ImageLuma8(img) => img.as_raw().iter().map(|&v| v != 0).collect(),
        DynamicImage::ImageLuma16(img) => img.as_raw().iter().map(|&v| v != 0).collect(),
        other => other
            .to_rgba8()
            .as_raw()
            .chunks_exact(4)
            .map(|p| p[0] != 0 || p[1] != 0 || p[2] != 0)
            .collect(),
    };
    let bytes = if png.is_grey8() {
        png.bytes
    } else {
        encode_l8(path, w, h, &fg_to_l8(&fg))?
    };
    Ok((fg, bytes))
}

/// 0 / 255 grey pixels of a mask.
pub(crate) fn fg_to_l8(fg: &[bool]) -> Vec<u8> {
    fg.iter().map(|&v| if v { 255 } else { 0 }).collect()
}

/// The rgb PNG bytes to store: the original file when nothing changes (colour space RGB and
/// no background removal), else the pixels converted to the colour space, then zeroed outside
/// `fg` when `Background::Remove` and a mask is given, re-encoded as an RGB8 PNG.
pub(crate) fn finish_rgb(
    path: &Path,
    png: Png,
    fg: Option<&[bool]>,
    options: &IngestOptions,
) -> Result<Vec<u8>, IngestError> {
    let remove = options.background == Background::Remove && fg.is_some();
    if !remove && options.color_space == ColorSpace::Rgb {
        return Ok(png.bytes);
    }
    let (w, h) = (png.width(), png.height());
    let mut px = png.image.into_rgb8().into_raw();
    color::convert_in_place(&mut px, options.color_space);
    if remove && let Some(fg) = fg {
        for (p, &keep) in px.chunks_exact_mut(3).zip(fg) {
            if !keep {
                p.fill(0);
            }
        }
    }
    encode_rgb8(path, w, h, &px)
}

/// Zeroes (= invalid) the depth outside `fg`.
pub(crate) fn zero_outside(depth: &mut [f32], fg: &[bool]) {
    for (d, &keep) in depth.iter_mut().zip(fg) {
        if !keep {
            *d = 0.0;
        }
    }
}

/// A single-channel floating-point TIFF as `f32` (width, height, row-major values).
pub fn read_tiff_f32(path: &Path) -> Result<(u32, u32, Vec<f32>), IngestError> {
    use tiff::decoder::{Decoder, DecodingResult};
    let bytes = read(path)?;
    let err = |source| IngestError::Tiff {
        path: path.to_path_buf(),
        error: source,
    };
    let mut decoder = Decoder::new(Cursor::new(bytes)).map_err(err)?;
    let (w, h) = decoder.dimensions().map_err(err)?;
    let values: Vec<f32> = match decoder.read_image().map_err(err)? {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        other => {
            return Err(IngestError::invalid(
                path,
                format!(
                    "expected a float32 depth TIFF, found {}",
                    result_kind(&other)
                ),
            ));
        }
    };
    if values.len() != w as usize * h as usize {
        return Err(IngestError::invalid(
            path,
            format!(
                "expected one channel: {} values for {w}×{h} pixels",
                values.len()
            ),
        ));
    }
    Ok((w, h, values))
}

fn result_kind(r: &tiff::decoder::DecodingResult) -> &'static str {
    use tiff::decoder::DecodingResult as R;
    match r {
        R::U8(_) => "uint8",
        R::U16(_) => "uint16",
        R::U32(_) => "uint32",
        R::U64(_) => "uint64",
        R::F16(_) => "float16",
        R::F32(_) => "float32",
        R::F64(_) => "float64",
        R::I8(_) => "int8",
        R::I16(_) => "int16",
        R::I32(_) => "int32",
        R::I64(_) => "int64",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_header() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        let bytes = encode_l8(&p, 3, 2, &[0, 255, 0, 7, 0, 0]).unwrap();
        assert_eq!(png_header(&bytes), Some((8, 0)));
        fs::write(&p, &bytes).unwrap();
        let png = read_png(&p).unwrap();
        assert!(png.is_grey8());
        let (fg, kept) = mask_from_png(&p, png).unwrap();
        assert_eq!(fg, [false, true, false, true, false, false]);
        assert_eq!(kept, bytes, "an 8-bit grey mask keeps its bytes");
    }

    #[test]
    fn corrupt_png_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.png");
        fs::write(&p, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let Err(err) = read_png(&p) else {
            panic!("decoded garbage")
        };
        assert!(err.to_string().contains("bad.png"), "{err}");
    }

    #[test]
    fn finish_rgb_keeps_or_converts() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let bytes = encode_rgb8(&p, 2, 1, &[255, 0, 0, 0, 0, 255]).unwrap();
        fs::write(&p, &bytes).unwrap();
        let opts = IngestOptions::default();
        assert_eq!(
            finish_rgb(&p, read_png(&p).unwrap(), None, &opts).unwrap(),
            bytes
        );
        let opts = IngestOptions {
            color_space: ColorSpace::Hsv,
            background: Background::Remove,
            ..IngestOptions::default()
        };
        let out = finish_rgb(&p, read_png(&p).unwrap(), Some(&[false, true]), &opts).unwrap();
        let img = image::load_from_memory(&out).unwrap().into_rgb8();
        assert_eq!(img.as_raw(), &[0, 0, 0, 120, 255, 255]);
    }

    #[test]
    fn tiff_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.tiff");
        fs::write(&p, b"II*\0garbage").unwrap();
        let err = read_tiff_f32(&p).unwrap_err();
        assert!(err.to_string().contains("d.tiff"), "{err}");
    }
}
