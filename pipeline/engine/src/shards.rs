//! Shard outputs: which shards of a stage are complete, and their merge into one version.

use std::collections::BTreeSet;
use std::fs;
use std::path::Path;

use grasp_io::IoError;

use crate::Shard;
use crate::output::io_err;

/// `Some((N, present shard indices))` when shard outputs of this fingerprint exist.
pub(crate) fn complete_shards(root: &Path) -> Option<(usize, BTreeSet<usize>)> {
    let Ok(entries) = fs::read_dir(root) else {
        return None;
    };
    let mut count = None;
    let mut present = BTreeSet::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        if let Some((i, n)) = name.split_once("-of-")
            && let (Ok(i), Ok(n)) = (i.parse::<usize>(), n.parse::<usize>())
        {
            if count.is_some_and(|c| c != n) {
                // Shards of different N for one fingerprint: keep the most recent N's set only.
                continue;
            }
            count = Some(n);
            present.insert(i);
        }
    }
    count.map(|c| (c, present))
}

pub(crate) fn merge_shards(root: &Path, count: usize, staging: &Path) -> Result<(), IoError> {
    for index in 0..count {
        let dir = root.join(Shard { index, count }.dir_name());
        for entry in fs::read_dir(&dir)
            .map_err(io_err("listing", &dir))?
            .flatten()
        {
            let src = entry.path();
            let dst_dir = staging.join(entry.file_name());
            if src.is_dir() {
                fs::create_dir_all(&dst_dir).map_err(io_err("creating folder", &dst_dir))?;
                for part in fs::read_dir(&src)
                    .map_err(io_err("listing", &src))?
                    .flatten()
                {
                    let dst = dst_dir.join(part.file_name());
                    fs::rename(part.path(), &dst).map_err(io_err("moving", &dst))?;
                }
            } else {
                let dst = staging.join(format!(
                    "shard-{index:04}-{}",
                    entry.file_name().to_string_lossy()
                ));
                fs::rename(&src, &dst).map_err(io_err("moving", &dst))?;
            }
        }
    }
    Ok(())
}
