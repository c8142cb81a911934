//! Samplers: random, grid and TPE. Each draws a trial's params from the space and the trials
//! that finished before the trial's round, with a random stream derived from the study seed
//! and the trial id only, so a study is the same run straight through or resumed.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::space::{Coord, ParamValues, Space};
use crate::tpe::{self, Observation, TpeSettings};
use crate::trials::{TrialRecord, TrialState};
use crate::{Direction, SearchError};

/// Which sampler, with its settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SamplerConfig {
    /// Independent uniform draws (log-uniform on log scales).
    Random,
    /// Every point of the grid once, in a seeded random order; the study ends when the grid
    /// is exhausted.
    Grid {
        /// Points per continuous axis (integers and stepped floats with at most this many
        /// values, and categoricals, use all of theirs). Default 5.
        #[serde(default = "five")]
        points: usize,
    },
    /// Tree-structured Parzen estimator (Optuna's default sampler; see [`crate::tpe`]).
    Tpe {
        /// Random trials before TPE starts. Default 10.
        #[serde(default = "ten")]
        n_startup_trials: usize,
        /// Candidates drawn from the good density per parameter. Default 24.
        #[serde(default = "twenty_four")]
        n_ei_candidates: usize,
        /// Weight of the prior component. Default 1.
        #[serde(default = "one_f")]
        prior_weight: f64,
        /// Share of the finished trials in the good set (at most 25 trials). Default 0.1.
        #[serde(default = "gamma")]
        gamma: f64,
    },
}

fn five() -> usize {
    5
}
fn ten() -> usize {
    10
}
fn twenty_four() -> usize {
    24
}
fn one_f() -> f64 {
    1.0
}
fn gamma() -> f64 {
    0.1
}

impl Default for SamplerConfig {
    fn default() -> Self {
        let t = TpeSettings::default();
        SamplerConfig::Tpe {
            n_startup_trials: t.n_startup_trials,
            n_ei_candidates: t.n_ei_candidates,
            prior_weight: t.prior_weight,
            gamma: t.gamma,
        }
    }
}

/// Largest grid a study may enumerate.
pub const MAX_GRID: usize = 1 << 20;

/// The random stream of one trial.
pub fn trial_rng(seed: u64, trial_id: u32) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (u64::from(trial_id) + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

impl SamplerConfig {
    pub fn validate(&self, space: &Space) -> Result<(), String> {
        match *self {
            SamplerConfig::Random => Ok(()),
            SamplerConfig::Grid { points } => {
                if points == 0 {
                    return Err("sampler.points: expected ≥ 1".into());
                }
                grid_size(space, points).map(|_| ())
            }
            SamplerConfig::Tpe {
                n_ei_candidates,
                prior_weight,
                gamma,
                ..
            } => {
                if n_ei_candidates == 0 {
                    return Err("sampler.n_ei_candidates: expected ≥ 1".into());
                }
                if !(prior_weight.is_finite() && prior_weight > 0.0) {
                    return Err("sampler.prior_weight: expected > 0".into());
                }
                if !(gamma > 0.0 && gamma <= 1.0) {
                    return Err("sampler.gamma: expected (0, 1]".into());
                }
                Ok(())
            }
        }
    }

    /// How many trials the sampler can draw (`None`: unbounded).
    pub fn capacity(&self, space: &Space) -> Option<usize> {
        match *self {
            SamplerConfig::Grid { points } => grid_size(space, points).ok(),
            _ => None,
        }
    }

    /// Draws trial `trial_id`'s params from `history` (the trials of earlier rounds). Returns
    /// the params and the sampler's label (`random`, `grid`, `tpe`, `tpe_startup`), or `None`
    /// when a grid is exhausted.
    pub fn suggest(
        &self,
        space: &Space,
        history: &[TrialRecord],
        trial_id: u32,
        seed: u64,
        direction: Direction,
    ) -> Result<Option<(ParamValues, &'static str)>, SearchError> {
        let mut rng = trial_rng(seed, trial_id);
        match *self {
            SamplerConfig::Random => Ok(Some((random(space, &mut rng), "random"))),
            SamplerConfig::Grid { points } => {
                let axes: Vec<Vec<Coord>> = space.values().map(|d| d.grid(points)).collect();
                let total = grid_size(space, points).map_err(SearchError::Config)?;
                // One seeded order of the whole grid (the same for every trial).
                let mut order: Vec<usize> = (0..total).collect();
                order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x6772_6964));
                let Some(&flat) = order.get(trial_id as usize) else {
                    return Ok(None);
                };
                let mut rest = flat;
                let mut out = ParamValues::new();
                for ((name, dist), axis) in space.iter().zip(&axes) {
                    let c = axis[rest % axis.len()];
                    rest /= axis.len();
                    out.insert(name.clone(), dist.value(c));
                }
                Ok(Some((out, "grid")))
            }
            SamplerConfig::Tpe {
                n_startup_trials,
                n_ei_candidates,
                prior_weight,
                gamma,
            } => {
                let settings = TpeSettings {
                    n_startup_trials,
                    n_ei_candidates,
                    prior_weight,
                    gamma,
                };
                let finished = split(history, direction, gamma);
                if finished.len() < n_startup_trials.max(1) {
                    return Ok(Some((random(space, &mut rng), "tpe_startup")));
                }
                let mut out = ParamValues::new();
                for (name, dist) in space {
                    let mut obs = Vec::with_capacity(finished.len());
                    for (t, good) in &finished {
                        let values = t.param_values()?;
                        if let Some(c) = values.get(name).and_then(|v| dist.coord_of(v)) {
                            obs.push(Observation {
                                coord: c,
                                good: *good,
                            });
                        }
                    }
                    let c = tpe::suggest(dist, &obs, &settings, &mut rng);
                    out.insert(name.clone(), dist.value(c));
                }
                Ok(Some((out, "tpe")))
            }
        }
    }
}

fn random(space: &Space, rng: &mut ChaCha8Rng) -> ParamValues {
    space
        .iter()
        .map(|(name, d)| (name.clone(), d.value(d.sample_uniform(rng))))
        .collect()
}

fn grid_size(space: &Space, points: usize) -> Result<usize, String> {
    let mut n: usize = 1;
    for (name, d) in space {
        n = n
            .checked_mul(d.grid(points).len())
            .filter(|n| *n <= MAX_GRID)
            .ok_or_else(|| {
                format!("sampler: the grid exceeds {MAX_GRID} points at param `{name}`")
            })?;
    }
    Ok(n)
}

/// The finished trials (complete and pruned), in trial order, each marked good or not: the
/// `n_below` best, complete trials by objective first, then pruned ones that got furthest
/// and, among those, by their last value.
fn split(history: &[TrialRecord], direction: Direction, gamma: f64) -> Vec<(&TrialRecord, bool)> {
    let mut finished: Vec<&TrialRecord> = history
        .iter()
        .filter(|t| match t.state {
            TrialState::Complete => t.objective.is_some_and(f64::is_finite),
            TrialState::Pruned => true,
            TrialState::Failed => false,
        })
        .collect();
    finished.sort_by_key(|t| t.trial_id);
    let n_below = tpe::n_below(gamma, finished.len());
    let mut ranked: Vec<&TrialRecord> = finished.clone();
    let key = |t: &TrialRecord| -> (u8, i64, f64) {
        // Lower sorts first. Complete before pruned; further pruned first; then by value.
        let sign = if direction == Direction::Maximize {
            -1.0
        } else {
            1.0
        };
        if t.state == TrialState::Complete {
            (0, 0, sign * t.objective.unwrap_or(f64::NAN))
        } else {
            let last = t.intermediate.last().copied().unwrap_or(f64::NAN);
            let v = if last.is_nan() {
                f64::INFINITY
            } else {
                sign * last
            };
            (1, -(t.intermediate.len() as i64), v)
        }
    };
    ranked.sort_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0)
            .then(ka.1.cmp(&kb.1))
            .then(ka.2.total_cmp(&kb.2))
            .then(a.trial_id.cmp(&b.trial_id))
    });
    let good: std::collections::BTreeSet<u32> =
        ranked.iter().take(n_below).map(|t| t.trial_id).collect();
    finished
        .into_iter()
        .map(|t| (t, good.contains(&t.trial_id)))
        .collect()
}
