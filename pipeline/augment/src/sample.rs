//! Decoded RGB-D samples and their conversion from and to schema records.

use std::io::Cursor;

use grasp_geom::GraspRect;
use grasp_schema::{GraspRecord, Image, SceneRecord};
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, GrayImage, ImageEncoder, ImageFormat, RgbImage};

use crate::{Affine2, AugmentError, TransformParams};

/// One grasp label of a [`Sample`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleGrasp {
    /// The rectangle, in this sample's pixels.
    pub rect: GraspRect,
    /// Positive label / successful trial.
    pub success: bool,
    /// Position of the record this label came from in the `grasps` slice given to
    /// [`decode_scene`] (kept through [`crate::apply`], so an augmented label can be traced
    /// to its original and [`encode_scene`] copies `label_source`, `score` and `trial`).
    pub index: u32,
}

/// A decoded RGB-D view with its grasp labels: what augmentation reads and writes, and what
/// the training data loader consumes.
///
/// Invariants (checked by [`Sample::check`], relied on by [`crate::apply`]): `depth_m`, when
/// present, holds `width × height` values (row-major, metres, `0.0` = invalid) and `mask`,
/// when present, has the rgb image's size.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub rgb: RgbImage,
    pub depth_m: Option<Vec<f32>>,
    /// Object mask, 0 = background.
    pub mask: Option<GrayImage>,
    pub grasps: Vec<SampleGrasp>,
}

impl Sample {
    /// `[width, height]` in pixels.
    pub fn size(&self) -> [u32; 2] {
        [self.rgb.width(), self.rgb.height()]
    }

    /// Checks the size invariants.
    pub fn check(&self) -> Result<(), AugmentError> {
        let [w, h] = self.size();
        let n = w as usize * h as usize;
        if let Some(d) = &self.depth_m
            && d.len() != n
        {
            return Err(AugmentError::Size(format!(
                "depth has {} values, rgb is {w}×{h}",
                d.len()
            )));
        }
        if let Some(m) = &self.mask
            && m.dimensions() != (w, h)
        {
            return Err(AugmentError::Size(format!(
                "mask is {}×{}, rgb is {w}×{h}",
                m.width(),
                m.height()
            )));
        }
        Ok(())
    }

    /// The rectangles alone.
    pub fn rects(&self) -> Vec<GraspRect> {
        self.grasps.iter().map(|g| g.rect).collect()
    }

    /// The same sample keeping only the labels whose [`SampleGrasp::index`] passes `keep`.
    #[must_use]
    pub fn with_grasps_where(mut self, keep: impl Fn(u32) -> bool) -> Sample {
        self.grasps.retain(|g| keep(g.index));
        self
    }
}

/// Decodes a scene row and its grasp rows (all of `grasps` are taken as this scene's, in the
/// given order) into a [`Sample`]: rgb and mask PNGs decoded to 8-bit RGB / grey, depth from
/// its little-endian float32 bytes.
pub fn decode_scene(scene: &SceneRecord, grasps: &[GraspRecord]) -> Result<Sample, AugmentError> {
    let id = || scene.scene_id.clone();
    let png = |img: &Image, what: &'static str| -> Result<image::DynamicImage, AugmentError> {
        let bytes = img.bytes.as_deref().ok_or_else(|| AugmentError::Decode {
            scene_id: id(),
            what,
            message: "no bytes".into(),
        })?;
        image::load_from_memory_with_format(bytes, ImageFormat::Png).map_err(|e| {
            AugmentError::Decode {
                scene_id: id(),
                what,
                message: e.to_string(),
            }
        })
    };
    let rgb = png(&scene.rgb, "rgb")?.into_rgb8();
    if rgb.dimensions() != (scene.width_px, scene.height_px) {
        return Err(AugmentError::Decode {
            scene_id: id(),
            what: "rgb",
            message: format!(
                "image is {}×{} but the row says {}×{}",
                rgb.width(),
                rgb.height(),
                scene.width_px,
                scene.height_px
            ),
        });
    }
    let mask = match &scene.mask {
        Some(m) if m.bytes.is_some() => Some(png(m, "mask")?.into_luma8()),
        _ => None,
    };
    let depth_m = match &scene.depth_m {
        Some(bytes) => Some(
            grasp_schema::decode_depth_m(bytes, scene.width_px, scene.height_px).map_err(|e| {
                AugmentError::Decode {
                    scene_id: id(),
                    what: "depth_m",
                    message: e.to_string(),
                }
            })?,
        ),
        None => None,
    };
    let grasps = grasps
        .iter()
        .enumerate()
        .map(|(i, g)| SampleGrasp {
            rect: GraspRect {
                x_px: g.x_px,
                y_px: g.y_px,
                width_px: g.width_px,
                jaw_px: g.jaw_px,
                theta_rad: g.theta_rad,
            },
            success: g.success,
            index: u32::try_from(i).expect("fewer than 2^32 grasps per scene"),
        })
        .collect();
    let sample = Sample {
        rgb,
        depth_m,
        mask,
        grasps,
    };
    sample.check().map_err(|e| AugmentError::Decode {
        scene_id: id(),
        what: "mask",
        message: e.to_string(),
    })?;
    Ok(sample)
}

/// PNG bytes of an 8-bit RGB image (deterministic: same pixels, same bytes).
pub fn encode_png_rgb(img: &RgbImage) -> Vec<u8> {
    encode_png(
        img.as_raw(),
        img.width(),
        img.height(),
        ExtendedColorType::Rgb8,
    )
}

/// PNG bytes of an 8-bit grey image.
pub fn encode_png_gray(img: &GrayImage) -> Vec<u8> {
    encode_png(
        img.as_raw(),
        img.width(),
        img.height(),
        ExtendedColorType::L8,
    )
}

fn encode_png(data: &[u8], w: u32, h: u32, kind: ExtendedColorType) -> Vec<u8> {
    let mut out = Vec::new();
    PngEncoder::new(Cursor::new(&mut out))
        .write_image(data, w, h, kind)
        .expect("encoding a PNG into memory cannot fail for a consistent buffer");
    out
}

/// The id of augmented copy `copy` of `original_id` under `params_json`.
pub fn augmented_scene_id(original_id: &str, copy: u32, params_json: &str) -> String {
    grasp_schema::content_id(&[
        b"grasp-augment",
        original_id.as_bytes(),
        &copy.to_le_bytes(),
        params_json.as_bytes(),
    ])
}

/// Rows of an augmented copy: the inverse of [`decode_scene`] for a transformed sample.
///
/// * `scene_id` = [`augmented_scene_id`] (content id of the original id, the copy index and
///   the params JSON); `augment_of` = the original's id; `augment_params` = the params JSON;
///   `source`, `object_id`, `source_path`, `depth_kind` and `sim` are kept (object-wise
///   splits stay valid); image paths are cleared (the images are generated).
/// * Camera: intrinsics are mapped through the transform (focal lengths scaled, principal
///   point mapped) and an in-plane rotation becomes a rotation of `world_from_camera` about
///   the optical axis. A mirror (no rigid camera produces it), or a rotation of a camera
///   with `fx ≠ fy`, leaves no pinhole model: intrinsics and pose are then `null`.
/// * Grasps: renumbered `0..` in the sample's order; `label_source`, `score` and `trial`
///   copied from `original_grasps[g.index]`.
pub fn encode_scene(
    original: &SceneRecord,
    original_grasps: &[GraspRecord],
    sample: &Sample,
    params: &TransformParams,
    copy: u32,
) -> Result<(SceneRecord, Vec<GraspRecord>), AugmentError> {
    sample.check()?;
    let params_json = serde_json::to_string(params).expect("params serialise");
    let scene_id = augmented_scene_id(&original.scene_id, copy, &params_json);
    let [w, h] = sample.size();
    let camera = map_camera(original, &params.affine());
    let scene = SceneRecord {
        scene_id: scene_id.clone(),
        source: original.source.clone(),
        object_id: original.object_id.clone(),
        width_px: w,
        height_px: h,
        rgb: Image::png(encode_png_rgb(&sample.rgb), None),
        mask: sample
            .mask
            .as_ref()
            .map(|m| Image::png(encode_png_gray(m), None)),
        depth_m: sample.depth_m.as_deref().map(grasp_schema::encode_depth_m),
        depth_kind: original.depth_kind.clone(),
        fx: camera.intrinsics.map(|k| k[0]),
        fy: camera.intrinsics.map(|k| k[1]),
        cx: camera.intrinsics.map(|k| k[2]),
        cy: camera.intrinsics.map(|k| k[3]),
        world_from_camera: camera.world_from_camera,
        source_path: original.source_path.clone(),
        sim: original.sim.clone(),
        augment_of: Some(original.scene_id.clone()),
        augment_params: Some(params_json),
    };
    let grasps = sample
        .grasps
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let orig = original_grasps.get(g.index as usize).ok_or_else(|| {
                AugmentError::Size(format!(
                    "label {} of scene {} has no original grasp record",
                    g.index, original.scene_id
                ))
            })?;
            Ok(GraspRecord {
                scene_id: scene_id.clone(),
                grasp_index: u32::try_from(i).expect("fewer than 2^32 grasps"),
                x_px: g.rect.x_px,
                y_px: g.rect.y_px,
                width_px: g.rect.width_px,
                jaw_px: g.rect.jaw_px,
                theta_rad: g.rect.theta_rad,
                success: g.success,
                label_source: orig.label_source.clone(),
                score: orig.score,
                trial: orig.trial.clone(),
            })
        })
        .collect::<Result<Vec<_>, AugmentError>>()?;
    Ok((scene, grasps))
}

struct Camera {
    /// fx, fy, cx, cy.
    intrinsics: Option<[f64; 4]>,
    world_from_camera: Option<Vec<f64>>,
}

/// The pinhole camera of the transformed image (see [`encode_scene`]).
fn map_camera(scene: &SceneRecord, m: &Affine2) -> Camera {
    let pose = scene.world_from_camera.clone();
    let (Some(fx), Some(fy), Some(cx), Some(cy)) = (scene.fx, scene.fy, scene.cx, scene.cy) else {
        // No intrinsics: an in-plane rotation still turns the pose, but without intrinsics
        // the pose cannot be used for back-projection anyway; keep it only when unchanged.
        let pure = m.b == 0.0 && m.c == 0.0 && m.a > 0.0 && m.d > 0.0;
        return Camera {
            intrinsics: None,
            world_from_camera: if pure { pose } else { None },
        };
    };
    let [cx2, cy2] = m.apply([cx, cy]);
    if m.b == 0.0 && m.c == 0.0 && m.a > 0.0 && m.d > 0.0 {
        // Scale and translation only: any fx, fy.
        return Camera {
            intrinsics: Some([m.a * fx, m.d * fy, cx2, cy2]),
            world_from_camera: pose,
        };
    }
    let isotropic = (fx - fy).abs() <= 1e-9 * fx.abs().max(fy.abs());
    if m.det() <= 0.0 || !m.is_similarity(1e-9) || !isotropic {
        return Camera {
            intrinsics: None,
            world_from_camera: None,
        };
    }
    // Linear part = s·[[cos α, sin α], [−sin α, cos α]]: the new camera frame is the old one
    // turned about z, X' = Rz·X with Rz = that rotation (pixel offsets ∝ X/Z, Y/Z when
    // fx = fy). world_from_camera' = world_from_camera · Rz⁻¹ = world_from_camera · Rzᵀ.
    let s = m.scale_factor();
    let (cos, sin) = (m.a / s, m.b / s);
    let world_from_camera = pose.filter(|p| p.len() == 16).map(|p| {
        // Rzᵀ (3×3 block) = [[cos, −sin, 0], [sin, cos, 0], [0, 0, 1]].
        let rt = [[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]];
        let mut out = p.clone();
        for row in 0..4 {
            for col in 0..3 {
                out[row * 4 + col] = (0..3).map(|k| p[row * 4 + k] * rt[k][col]).sum();
            }
        }
        out
    });
    Camera {
        intrinsics: Some([s * fx, s * fy, cx2, cy2]),
        world_from_camera,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(fx: f64, fy: f64) -> SceneRecord {
        SceneRecord {
            scene_id: "s".into(),
            source: "sim".into(),
            object_id: "o".into(),
            width_px: 4,
            height_px: 4,
            rgb: Image::default(),
            mask: None,
            depth_m: None,
            depth_kind: None,
            fx: Some(fx),
            fy: Some(fy),
            cx: Some(1.5),
            cy: Some(1.5),
            world_from_camera: Some(vec![
                1.0, 0.0, 0.0, 10.0, 0.0, 1.0, 0.0, 20.0, 0.0, 0.0, 1.0, 30.0, 0.0, 0.0, 0.0, 1.0,
            ]),
            source_path: "p".into(),
            sim: None,
            augment_of: None,
            augment_params: None,
        }
    }

    /// Projects camera-frame point `x` with intrinsics k.
    fn project(k: [f64; 4], x: [f64; 3]) -> [f64; 2] {
        [k[0] * x[0] / x[2] + k[2], k[1] * x[1] / x[2] + k[3]]
    }

    #[test]
    fn rotated_camera_projects_world_points_where_the_image_moved_them() {
        let sc = scene(500.0, 500.0);
        let m = Affine2::rotate_about(0.6, [1.5, 1.5]).then(&Affine2::scale(0.5));
        let cam = map_camera(&sc, &m);
        let k2 = cam.intrinsics.unwrap();
        let pose2 = cam.world_from_camera.unwrap();
        // A camera point, its world position, and its position in the new camera frame.
        let xc = [0.1, -0.2, 1.3];
        let pw = [xc[0] + 10.0, xc[1] + 20.0, xc[2] + 30.0];
        // Invert pose2 (rotation + translation): x' = Rᵀ (pw − t).
        let r = |i: usize, j: usize| pose2[i * 4 + j];
        let d = [pw[0] - pose2[3], pw[1] - pose2[7], pw[2] - pose2[11]];
        let x2 = [0, 1, 2].map(|j| (0..3).map(|i| r(i, j) * d[i]).sum::<f64>());
        let expect = m.apply(project([500.0, 500.0, 1.5, 1.5], xc));
        let got = project(k2, x2);
        assert!((expect[0] - got[0]).abs() < 1e-9 && (expect[1] - got[1]).abs() < 1e-9);
    }

    #[test]
    fn mirrors_and_anisotropic_rotations_drop_the_camera() {
        let flip = Affine2::flip_h(4);
        assert!(map_camera(&scene(500.0, 500.0), &flip).intrinsics.is_none());
        let rot = Affine2::rotate(0.3);
        assert!(map_camera(&scene(500.0, 510.0), &rot).intrinsics.is_none());
        let zoom = Affine2::scale_about(2.0, [1.5, 1.5]);
        let cam = map_camera(&scene(500.0, 510.0), &zoom);
        assert_eq!(cam.intrinsics, Some([1000.0, 1020.0, 1.5, 1.5]));
    }
}
