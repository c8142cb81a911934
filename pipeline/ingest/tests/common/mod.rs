//! Helpers shared by the integration tests: the sample-data lookup, image writers and a
//! minimal MATLAB v5 writer for fixtures.
#![allow(dead_code)]

use std::fs;
use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma, Rgb};

/// The shared sample data's `sub` folder (see [`grasp_io::sample_data::find`]: missing data
/// fails under CI and skips elsewhere).
pub fn sample_data(sub: &str) -> Option<PathBuf> {
    grasp_io::sample_data::find(sub)
}

pub fn write_rgb(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 3]) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    ImageBuffer::<Rgb<u8>, Vec<u8>>::from_fn(w, h, |x, y| Rgb(f(x, y)))
        .save(path)
        .unwrap();
}

pub fn write_l8(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    ImageBuffer::<Luma<u8>, Vec<u8>>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}

pub fn write_l16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}

/// Copies a fixture folder (recursively) into `to`.
pub fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// A numeric MATLAB array for [`write_mat`]: values in column-major order.
pub enum MatData {
    Double(Vec<f64>),
    Int64(Vec<i64>),
}

/// Writes an uncompressed MATLAB v5 (level 5) file holding numeric matrices, the format
/// `scipy.io.savemat` writes (`meta.mat` of GraspNet / YCB-Video).
pub fn write_mat(path: &Path, arrays: &[(&str, &[u32], MatData)]) {
    fn pad8(v: &mut Vec<u8>) {
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
    }
    fn element(out: &mut Vec<u8>, kind: u32, data: &[u8]) {
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
        pad8(out);
    }
    const MI_INT8: u32 = 1;
    const MI_INT32: u32 = 5;
    const MI_UINT32: u32 = 6;
    const MI_DOUBLE: u32 = 9;
    const MI_INT64: u32 = 12;
    const MI_MATRIX: u32 = 14;
    const MX_DOUBLE: u32 = 6;
    const MX_INT64: u32 = 14;

    let mut out = Vec::new();
    let mut text = b"MATLAB 5.0 MAT-file, written by the grasp-ingest tests".to_vec();
    text.resize(116, b' ');
    out.extend_from_slice(&text);
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for (name, dims, data) in arrays {
        let mut body = Vec::new();
        let (class, kind, bytes): (u32, u32, Vec<u8>) = match data {
            MatData::Double(v) => (
                MX_DOUBLE,
                MI_DOUBLE,
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ),
            MatData::Int64(v) => (
                MX_INT64,
                MI_INT64,
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ),
        };
        let mut flags = class.to_le_bytes().to_vec();
        flags.extend_from_slice(&0u32.to_le_bytes());
        element(&mut body, MI_UINT32, &flags);
        let dims: Vec<u8> = dims
            .iter()
            .flat_map(|d| (*d as i32).to_le_bytes())
            .collect();
        element(&mut body, MI_INT32, &dims);
        element(&mut body, MI_INT8, name.as_bytes());
        element(&mut body, kind, &bytes);
        out.extend_from_slice(&MI_MATRIX.to_le_bytes());
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(&body);
    }
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    fs::write(path, out).unwrap();
}
