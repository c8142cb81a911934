//! Pruners: whether a running trial should stop after epoch k, given what it reported so far
//! and the trials that finished before it started (a fixed snapshot, so that decisions do not
//! depend on which parallel trial finished first).

use serde::{Deserialize, Serialize};

use crate::Direction;
use crate::trials::{TrialRecord, TrialState};

/// Which pruner, with its settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PrunerConfig {
    /// Never prune.
    None,
    /// Optuna's `MedianPruner`: after `n_warmup_epochs`, and once `n_startup_trials` trials
    /// have completed, prune a trial whose best value so far is worse than the median of the
    /// completed trials' values at the same epoch (every `interval_epochs`).
    Median {
        /// Completed trials needed before anything is pruned. Default 5.
        #[serde(default = "five")]
        n_startup_trials: usize,
        /// Epochs (from 0) in which no trial is pruned. Default 0.
        #[serde(default)]
        n_warmup_epochs: usize,
        /// Check every this many epochs after the warm-up. Default 1.
        #[serde(default = "one")]
        interval_epochs: usize,
    },
    /// Optuna's asynchronous `SuccessiveHalvingPruner`: rung r is reached after
    /// `min_resource · reduction_factor^(min_early_stopping_rate + r)` epochs; a trial goes on
    /// past a rung only if its value there is in the best `1 / reduction_factor` of every
    /// value recorded at that rung (its own included; at least the best one goes on).
    SuccessiveHalving {
        /// Epochs before the first rung. Default 1.
        #[serde(default = "one")]
        min_resource: usize,
        /// η. Default 3.
        #[serde(default = "three")]
        reduction_factor: usize,
        /// Rungs skipped at the start. Default 0.
        #[serde(default)]
        min_early_stopping_rate: u32,
    },
}

fn one() -> usize {
    1
}
fn three() -> usize {
    3
}
fn five() -> usize {
    5
}

impl Default for PrunerConfig {
    fn default() -> Self {
        PrunerConfig::Median {
            n_startup_trials: 5,
            n_warmup_epochs: 0,
            interval_epochs: 1,
        }
    }
}

impl PrunerConfig {
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            PrunerConfig::Median {
                interval_epochs: 0, ..
            } => Err("pruner.interval_epochs: expected ≥ 1".into()),
            PrunerConfig::SuccessiveHalving {
                min_resource,
                reduction_factor,
                ..
            } if min_resource == 0 || reduction_factor < 2 => Err(
                "pruner: successive_halving needs min_resource ≥ 1 and reduction_factor ≥ 2".into(),
            ),
            _ => Ok(()),
        }
    }

    /// Whether to prune a trial that has reported `values` (epoch 0 first; the last is the
    /// current epoch's), given the finished trials `history`.
    pub fn should_prune(
        &self,
        values: &[f64],
        history: &[TrialRecord],
        direction: Direction,
    ) -> bool {
        let Some((&current, _)) = values.split_last() else {
            return false;
        };
        let epoch = values.len() - 1;
        match *self {
            PrunerConfig::None => false,
            PrunerConfig::Median {
                n_startup_trials,
                n_warmup_epochs,
                interval_epochs,
            } => {
                let complete: Vec<&TrialRecord> = history
                    .iter()
                    .filter(|t| t.state == TrialState::Complete)
                    .collect();
                if complete.len() < n_startup_trials
                    || epoch < n_warmup_epochs
                    || !(epoch - n_warmup_epochs).is_multiple_of(interval_epochs)
                {
                    return false;
                }
                let mut at: Vec<f64> = complete
                    .iter()
                    .filter_map(|t| t.at(epoch))
                    .filter(|v| !v.is_nan())
                    .collect();
                if at.is_empty() {
                    return false;
                }
                let best_so_far = values
                    .iter()
                    .copied()
                    .filter(|v| !v.is_nan())
                    .reduce(|a, b| direction.better_of(a, b));
                let Some(best_so_far) = best_so_far else {
                    return true;
                };
                at.sort_by(f64::total_cmp);
                let m = at.len();
                let median = if m % 2 == 1 {
                    at[m / 2]
                } else {
                    0.5 * (at[m / 2 - 1] + at[m / 2])
                };
                direction.is_better(median, best_so_far)
            }
            PrunerConfig::SuccessiveHalving {
                min_resource,
                reduction_factor,
                min_early_stopping_rate,
            } => {
                let resource = epoch + 1;
                // Is `resource` a rung?
                let mut rung_resource = min_resource
                    .saturating_mul(reduction_factor.saturating_pow(min_early_stopping_rate));
                while rung_resource < resource {
                    rung_resource = rung_resource.saturating_mul(reduction_factor);
                }
                if rung_resource != resource {
                    return false;
                }
                if current.is_nan() {
                    return true;
                }
                let mut competing: Vec<f64> = history
                    .iter()
                    .filter(|t| t.state != TrialState::Failed)
                    .filter_map(|t| t.at(epoch))
                    .filter(|v| !v.is_nan())
                    .collect();
                competing.push(current);
                // Best first.
                competing.sort_by(|a, b| {
                    if direction.is_better(*a, *b) {
                        std::cmp::Ordering::Less
                    } else if direction.is_better(*b, *a) {
                        std::cmp::Ordering::Greater
                    } else {
                        std::cmp::Ordering::Equal
                    }
                });
                let idx = (competing.len() / reduction_factor).saturating_sub(1);
                direction.is_better(competing[idx], current)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trials::TrialParam;

    fn done(id: u32, values: &[f64]) -> TrialRecord {
        TrialRecord {
            study: "s".into(),
            trial_id: id,
            state: TrialState::Complete,
            params_json: "{}".into(),
            params: Vec::<TrialParam>::new(),
            intermediate: values.to_vec(),
            objective: values.iter().copied().reduce(f64::max),
            direction: "maximize".into(),
            seconds: 0.0,
            seed: 0,
            sampler: "random".into(),
            error: None,
        }
    }

    #[test]
    fn median_prunes_the_bad_after_warmup_and_startup() {
        let history: Vec<_> = (0..5)
            .map(|i| done(i, &[0.4, 0.5 + 0.01 * f64::from(i), 0.6]))
            .collect();
        let p = PrunerConfig::Median {
            n_startup_trials: 5,
            n_warmup_epochs: 1,
            interval_epochs: 1,
        };
        let max = Direction::Maximize;
        assert!(!p.should_prune(&[0.0], &history, max), "warm-up");
        assert!(p.should_prune(&[0.0, 0.1], &history, max));
        assert!(!p.should_prune(&[0.0, 0.9], &history, max));
        assert!(!p.should_prune(&[0.0, 0.1], &history[..4], max), "startup");
        // Minimising, the same values are good.
        assert!(!p.should_prune(&[0.0, 0.1], &history, Direction::Minimize));
    }

    #[test]
    fn successive_halving_keeps_the_top_third_at_rungs() {
        let p = PrunerConfig::SuccessiveHalving {
            min_resource: 1,
            reduction_factor: 3,
            min_early_stopping_rate: 0,
        };
        let history: Vec<_> = (0..5)
            .map(|i| done(i, &[0.1 * f64::from(i), 0.0, 0.5]))
            .collect();
        let max = Direction::Maximize;
        // Rung at 1 epoch: competing 0, .1, .2, .3, .4 and the current; 6 / 3 = 2 go on.
        assert!(!p.should_prune(&[0.35], &history, max));
        assert!(p.should_prune(&[0.25], &history, max));
        // Epoch 2 (resource 2) is no rung; resource 3 is.
        assert!(!p.should_prune(&[0.35, 0.0], &history, max));
        assert!(p.should_prune(&[0.35, 0.0, 0.1], &history, max));
    }
}
