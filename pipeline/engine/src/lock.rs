//! The workspace lock (exclusive for a run, shared between shard processes) and the clean-up
//! of what killed runs left behind.

use std::fs;

use grasp_io::{IoError, Workspace};

use crate::output::io_err;
use crate::{EngineError, Plan};

/// The workspace lock: exclusive for a plain run, shared between shard processes. In an object
/// store it is an object with a lease (`grasp_io::remote`); the local cache is locked too, so
/// two processes on one host never share a cache folder's staging.
pub(crate) struct WorkspaceLock {
    _file: fs::File,
    _remote: Option<grasp_io::remote::RemoteLock>,
}

pub(crate) fn lock(
    workspace: &Workspace,
    shared: bool,
    run_id: &str,
) -> Result<WorkspaceLock, EngineError> {
    let file = lock_local(workspace, shared)?;
    let remote = match workspace.remote() {
        Some(r) => Some(r.lock(run_id, shared)?),
        None => None,
    };
    Ok(WorkspaceLock {
        _file: file,
        _remote: remote,
    })
}

fn lock_local(workspace: &Workspace, shared: bool) -> Result<fs::File, EngineError> {
    let path = workspace.lock_path();
    fs::create_dir_all(path.parent().expect("lock parent"))
        .map_err(IoError::io("creating folder", &path))?;
    let mut file = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(IoError::io("opening lock", &path))?;
    let got = if shared {
        file.try_lock_shared()
    } else {
        file.try_lock()
    };
    match got {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            let holder = fs::read_to_string(&path).unwrap_or_default();
            let holder = holder.trim();
            return Err(EngineError::Locked {
                workspace: workspace.root().display().to_string(),
                holder: if holder.is_empty() {
                    String::new()
                } else {
                    format!(" ({holder})")
                },
            });
        }
        Err(fs::TryLockError::Error(e)) => return Err(IoError::io("locking", &path)(e).into()),
    }
    if !shared {
        use std::io::{Seek, Write};
        let _ = file.set_len(0);
        let _ = file.seek(std::io::SeekFrom::Start(0));
        let _ = write!(file, "pid {}", std::process::id());
    }
    Ok(file)
}

/// Removes what killed runs left behind: staging folders and uncommitted versions (in the
/// store too: prefixes of versions no manifest names, which only an exclusive run may judge).
pub(crate) fn clean_leftovers(plan: &Plan) -> Result<(), EngineError> {
    let ws = &plan.workspace;
    if let Some(remote) = ws.remote() {
        for stage in &plan.stages {
            let current = ws.read_manifest(&stage.output)?.map(|m| m.version);
            for v in ws.stored_versions(&stage.output)? {
                if current.as_deref() != Some(v.as_str()) {
                    tracing::info!("removing uncommitted version {}/{v}", stage.output);
                    ws.unpublish_dir(&ws.output_dir(&stage.output).join(&v))?;
                }
            }
            remote.prune_shards(
                &format!("stages/{}/shards", stage.output),
                &stage.fingerprint,
            )?;
        }
    }
    let staging = ws.staging_dir();
    if staging.is_dir() {
        fs::remove_dir_all(&staging).map_err(io_err("removing", &staging))?;
    }
    for stage in &plan.stages {
        let dir = ws.output_dir(&stage.output);
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        let current = ws.read_manifest(&stage.output)?.map(|m| m.version);
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_version = name.starts_with("v-");
            let is_tmp = name.starts_with('.');
            if (is_version && current.as_deref() != Some(name.as_str())) || is_tmp {
                let p = entry.path();
                if p.is_dir() {
                    fs::remove_dir_all(&p).map_err(io_err("removing", &p))?;
                } else {
                    fs::remove_file(&p).map_err(io_err("removing", &p))?;
                }
            }
        }
    }
    Ok(())
}
