//! `.npy` files: a size check before ndarray-npy allocates.

/// Checks the sizes an `.npy` header declares against the file, before ndarray-npy reads it:
/// ndarray-npy allocates the header and the whole array up front, so a corrupt header
/// declaring terabytes aborted the process (a failed allocation, not even a panic). A header
/// that does not parse is left to ndarray-npy's own error. Used by every reader of `.npy`
/// files (GraspNet labels, DEM terrain).
pub fn check_npy_sizes(bytes: &[u8]) -> Result<(), String> {
    // Magic (6 bytes), version (2), header length (2 bytes in version 1, else 4), header.
    if bytes.len() < 10 || !bytes.starts_with(b"\x93NUMPY") {
        return Ok(());
    }
    let (start, header_len) = match (bytes[6], bytes.get(8..12)) {
        (1, _) => (10, usize::from(u16::from_le_bytes([bytes[8], bytes[9]]))),
        (_, Some(b)) => (12, u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize),
        (_, None) => return Ok(()),
    };
    if start + header_len > bytes.len() {
        return Err(format!(
            "the header claims {header_len} bytes, the file has {}",
            bytes.len()
        ));
    }
    let Ok(header) = ndarray_npy::npy::header::Header::from_reader(&mut &bytes[..]) else {
        return Ok(());
    };
    let elements = header
        .shape
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d));
    match elements {
        Some(n) if n <= bytes.len() - start - header_len => Ok(()),
        _ => Err(format!(
            "shape {:?} does not fit in the file's {} bytes",
            header.shape,
            bytes.len()
        )),
    }
}
