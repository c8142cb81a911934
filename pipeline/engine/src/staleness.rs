//! Whether a stage must run, and why: no committed output, an input rerun with other
//! results, or a fingerprint that differs (with the diff of the params that changed).

use std::collections::BTreeSet;

use crate::{EngineError, Plan, PlannedStage};

/// Decides whether a stage must run, and why.
pub(crate) fn staleness(plan: &Plan, stage: &PlannedStage) -> Result<Option<String>, EngineError> {
    let Some(m) = plan.workspace.read_manifest(&stage.output)? else {
        return Ok(Some("no committed output".into()));
    };
    // Inputs rerun since with other results (same fingerprint: `--force`, changed stage code).
    let mut rerun = Vec::new();
    for (input, read) in &m.input_digests {
        let Some(up) = plan.stage(input) else {
            continue;
        };
        if let Some(now) = plan.workspace.read_manifest(&up.output)?
            && now.content_digest.as_ref().is_some_and(|d| d != read)
        {
            rerun.push(format!(
                "input `{input}` was rerun with other results ({})",
                now.version
            ));
        }
    }
    if m.fingerprint == stage.fingerprint {
        return Ok((!rerun.is_empty()).then(|| rerun.join("; ")));
    }
    let mut why = Vec::new();
    if m.kind != stage.kind.kind() {
        why.push(format!("kind changed ({} → {})", m.kind, stage.kind.kind()));
    }
    if m.engine_version != crate::ENGINE_VERSION {
        why.push(format!(
            "engine version changed ({} → {})",
            m.engine_version,
            crate::ENGINE_VERSION
        ));
    }
    let mut changed = Vec::new();
    diff_json("", &m.params, &stage.params, &mut changed);
    if !changed.is_empty() {
        why.push(format!("params changed: {}", changed.join(", ")));
    }
    for (input, fp) in &stage.input_fingerprints {
        match m.inputs.get(input) {
            Some(old) if old == fp => {}
            Some(_) => why.push(format!("input `{input}` changed")),
            None => why.push(format!("new input `{input}`")),
        }
    }
    for input in m.inputs.keys() {
        if !stage.input_fingerprints.contains_key(input) {
            why.push(format!("input `{input}` removed"));
        }
    }
    if m.source_digest != stage.source_digest {
        why.push("source files changed".into());
    }
    why.extend(rerun);
    if why.is_empty() {
        why.push("stage code version changed".into());
    }
    Ok(Some(why.join("; ")))
}

fn diff_json(
    prefix: &str,
    old: &serde_json::Value,
    new: &serde_json::Value,
    out: &mut Vec<String>,
) {
    use serde_json::Value;
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for k in keys {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => diff_json(&p, x, y, out),
                    (None, Some(y)) => out.push(format!("{p} (new: {y})")),
                    (Some(x), None) => out.push(format!("{p} (removed: {x})")),
                    (None, None) => {}
                }
            }
        }
        (a, b) if a != b => out.push(format!(
            "{} ({a} → {b})",
            if prefix.is_empty() { "params" } else { prefix }
        )),
        _ => {}
    }
}
