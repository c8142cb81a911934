//! Lineage: every stage execution as a row of the `runs` table, and the clock it is stamped
//! with.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

use grasp_io::{TableWriter, WriteOptions};
use grasp_schema::{RunRecord, Table};

use crate::{EngineError, Plan, PlannedStage, Shard};

pub(crate) fn now_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

/// The current UTC time as RFC 3339 (for log lines), without a date-time dependency.
pub(crate) fn now_rfc3339() -> String {
    let us = now_us();
    let secs = us.div_euclid(1_000_000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        us.rem_euclid(1_000_000) / 1000
    )
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn record_lineage(
    plan: &Plan,
    stage: &PlannedStage,
    run_id: &str,
    outcome: &str,
    error: Option<String>,
    rows: &BTreeMap<String, u64>,
    started_at: i64,
    ended_at: i64,
    shard: Option<Shard>,
    lock: &Mutex<()>,
) -> Result<(), EngineError> {
    let _guard = lock
        .lock()
        .map_err(|_| EngineError::Selection("lineage lock poisoned".into()))?;
    let record = RunRecord {
        run_id: run_id.to_owned(),
        pipeline: plan.path.display().to_string(),
        stage: stage.name.clone(),
        kind: stage.kind.kind().to_owned(),
        fingerprint: stage.fingerprint.clone(),
        params_json: crate::fingerprint::canonical_json(&stage.params),
        inputs_json: serde_json::to_string(&stage.input_fingerprints).expect("json"),
        output_rows_json: serde_json::to_string(rows).expect("json"),
        started_at,
        ended_at,
        outcome: outcome.to_owned(),
        error,
        log_path: PathBuf::from("logs")
            .join(&stage.name)
            .join(format!("{run_id}.log"))
            .display()
            .to_string(),
        shard: shard.map(|s| s.to_string()),
    };
    let options = WriteOptions {
        part_prefix: format!(
            "{run_id}-{}-{}-",
            stage.name,
            shard.map_or("all".into(), |s| s.dir_name())
        ),
        ..WriteOptions::default()
    };
    let mut w = TableWriter::create(plan.workspace.runs_dir(), Table::Runs, options)?;
    w.write_records(&[record])?;
    for part in w.finish()?.parts {
        plan.workspace.publish_file(&part)?;
    }
    Ok(())
}
