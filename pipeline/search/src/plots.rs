//! Plot data for the report, from a `trials` table: optimisation history, parameter
//! importance, and slices (parameter value vs objective). Pure functions; the same figures are
//! in `sql/search_history.sql` and `sql/search_importance.sql`.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::Direction;
use crate::trials::{TrialRecord, TrialState};

/// One point of the optimisation history.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HistoryPoint {
    pub trial_id: u32,
    pub state: TrialState,
    /// The trial's objective (complete trials only).
    pub objective: Option<f64>,
    /// The best objective of the complete trials up to and including this one.
    pub best_so_far: Option<f64>,
}

/// Every trial in id order with its objective and the best so far.
pub fn optimization_history(trials: &[TrialRecord], direction: Direction) -> Vec<HistoryPoint> {
    let mut sorted: Vec<&TrialRecord> = trials.iter().collect();
    sorted.sort_by_key(|t| t.trial_id);
    let mut best: Option<f64> = None;
    sorted
        .into_iter()
        .map(|t| {
            let objective = t.objective.filter(|_| t.state == TrialState::Complete);
            if let Some(v) = objective {
                best = Some(best.map_or(v, |b| direction.better_of(b, v)));
            }
            HistoryPoint {
                trial_id: t.trial_id,
                state: t.state,
                objective,
                best_so_far: best,
            }
        })
        .collect()
}

/// A parameter's (value, trial id, objective) rows.
type Rows = Vec<(f64, u32, f64)>;

/// Number of bins of a numeric parameter in [`param_importance`].
pub const IMPORTANCE_BINS: usize = 4;

/// A parameter's importance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Importance {
    pub param: String,
    /// Share of the objective's variance explained by the parameter's bins (η²).
    pub eta_squared: f64,
    /// η² normalised so that the parameters' importances sum to 1 (0 for all when nothing
    /// varies).
    pub importance: f64,
}

/// Parameter importance by a first-order variance split over binned marginals (a simple
/// cousin of fANOVA without the random forest): over the complete trials, each parameter's
/// values are put into bins — categoricals one bin per choice, numeric parameters
/// [`IMPORTANCE_BINS`] equal-count bins by value (`NTILE` over value, then trial id) — and its
/// `η² = Σ_b n_b (ȳ_b − ȳ)² / Σ_i (y_i − ȳ)²` is the share of the objective's variance that the
/// bin means explain. Importances are the η² normalised to sum to 1. Interactions are not
/// separated, and with few trials per bin η² is biased upward: read it as a ranking.
/// Sorted by importance, largest first (then by name).
pub fn param_importance(trials: &[TrialRecord]) -> Vec<Importance> {
    let complete: Vec<&TrialRecord> = trials
        .iter()
        .filter(|t| t.state == TrialState::Complete && t.objective.is_some_and(f64::is_finite))
        .collect();
    // param → (kind, [(value, trial_id, objective)])
    let mut by: BTreeMap<&str, (&str, Rows)> = BTreeMap::new();
    for t in &complete {
        for p in &t.params {
            by.entry(p.name.as_str())
                .or_insert_with(|| (p.kind.as_str(), Vec::new()))
                .1
                .push((p.value, t.trial_id, t.objective.unwrap_or(f64::NAN)));
        }
    }
    let mut out: Vec<Importance> = by
        .into_iter()
        .map(|(name, (kind, mut rows))| {
            rows.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let n = rows.len();
            let bins: Vec<i64> = if kind == "categorical" {
                rows.iter().map(|r| r.0 as i64).collect()
            } else {
                (0..n).map(|i| ntile(IMPORTANCE_BINS, n, i)).collect()
            };
            let mean = rows.iter().map(|r| r.2).sum::<f64>() / n.max(1) as f64;
            let total: f64 = rows.iter().map(|r| (r.2 - mean).powi(2)).sum();
            let mut groups: BTreeMap<i64, (f64, usize)> = BTreeMap::new();
            for (r, b) in rows.iter().zip(&bins) {
                let g = groups.entry(*b).or_default();
                g.0 += r.2;
                g.1 += 1;
            }
            let between: f64 = groups
                .values()
                .map(|(s, c)| *c as f64 * (s / *c as f64 - mean).powi(2))
                .sum();
            let eta_squared = if total > 0.0 { between / total } else { 0.0 };
            Importance {
                param: name.to_owned(),
                eta_squared,
                importance: 0.0,
            }
        })
        .collect();
    let sum: f64 = out.iter().map(|i| i.eta_squared).sum();
    for i in &mut out {
        i.importance = if sum > 0.0 { i.eta_squared / sum } else { 0.0 };
    }
    out.sort_by(|a, b| {
        b.importance
            .total_cmp(&a.importance)
            .then(a.param.cmp(&b.param))
    });
    out
}

/// SQL's `NTILE(bins)` bucket (1-based) of row `i` of `n`: the first `n % bins` buckets get
/// one row more.
fn ntile(bins: usize, n: usize, i: usize) -> i64 {
    let bins = bins.min(n).max(1);
    let small = n / bins;
    let big = n % bins;
    let in_big = big * (small + 1);
    if i < in_big {
        (i / (small + 1)) as i64 + 1
    } else {
        ((i - in_big) / small.max(1) + big) as i64 + 1
    }
}

/// One point of a slice plot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlicePoint {
    pub param: String,
    pub trial_id: u32,
    /// The value as a number (choice index for categoricals).
    pub value: f64,
    /// The value as text.
    pub label: String,
    pub objective: f64,
}

/// Parameter value vs objective for every complete trial and parameter, by param then trial.
pub fn slices(trials: &[TrialRecord]) -> Vec<SlicePoint> {
    let mut out: Vec<SlicePoint> = trials
        .iter()
        .filter(|t| t.state == TrialState::Complete)
        .filter_map(|t| t.objective.map(|o| (t, o)))
        .flat_map(|(t, o)| {
            t.params.iter().map(move |p| SlicePoint {
                param: p.name.clone(),
                trial_id: t.trial_id,
                value: p.value,
                label: p.label.clone(),
                objective: o,
            })
        })
        .collect();
    out.sort_by(|a, b| a.param.cmp(&b.param).then(a.trial_id.cmp(&b.trial_id)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trials::TrialParam;

    /// The fixture of `sql/search_history.slt` and `sql/search_importance.slt`, study s.
    fn fixture() -> Vec<TrialRecord> {
        let rows = [
            (0, TrialState::Complete, Some(0.1), 1.0, 0),
            (1, TrialState::Complete, Some(0.3), 2.0, 1),
            (2, TrialState::Pruned, None, 3.0, 0),
            (3, TrialState::Complete, Some(0.2), 4.0, 0),
            (4, TrialState::Complete, Some(0.5), 5.0, 1),
            (5, TrialState::Failed, None, 9.0, 1),
            (6, TrialState::Complete, Some(0.4), 6.0, 0),
        ];
        rows.iter()
            .map(|&(id, state, objective, x, c)| TrialRecord {
                study: "s".into(),
                trial_id: id,
                state,
                params_json: String::new(),
                params: vec![
                    TrialParam {
                        name: "c".into(),
                        kind: "categorical".into(),
                        value: f64::from(c),
                        label: ["a", "b"][c as usize].into(),
                    },
                    TrialParam {
                        name: "x".into(),
                        kind: "float".into(),
                        value: x,
                        label: x.to_string(),
                    },
                ],
                intermediate: Vec::new(),
                objective,
                direction: "maximize".into(),
                seconds: 0.0,
                seed: 0,
                sampler: "random".into(),
                error: None,
            })
            .collect()
    }

    #[test]
    fn plot_data_matches_the_sql_fixtures() {
        let t = fixture();
        let best: Vec<Option<f64>> = optimization_history(&t, Direction::Maximize)
            .iter()
            .map(|h| h.best_so_far)
            .collect();
        assert_eq!(best, [0.1, 0.3, 0.3, 0.3, 0.5, 0.5, 0.5].map(Some).to_vec());
        let imp = param_importance(&t);
        assert_eq!(imp[0].param, "x");
        assert!((imp[0].eta_squared - 0.8).abs() < 1e-9);
        assert!((imp[1].eta_squared - 1.0 / 3.0).abs() < 1e-9);
        assert!((imp[0].importance - 0.705_882).abs() < 1e-6);
        assert!((imp[1].importance - 0.294_118).abs() < 1e-6);
        let s = slices(&t);
        assert_eq!(s.len(), 10);
        assert_eq!((s[0].param.as_str(), s[0].label.as_str()), ("c", "a"));
    }

    #[test]
    fn ntile_matches_sql() {
        // NTILE(4) over 10 rows: 1 1 1 2 2 2 3 3 4 4.
        let got: Vec<i64> = (0..10).map(|i| ntile(4, 10, i)).collect();
        assert_eq!(got, vec![1, 1, 1, 2, 2, 2, 3, 3, 4, 4]);
        let got: Vec<i64> = (0..3).map(|i| ntile(4, 3, i)).collect();
        assert_eq!(got, vec![1, 2, 3]);
    }
}
