//! The search space: one distribution per `train` parameter, addressed by its path in the
//! `train` params (`optimizer.lr`, `batch_size`, `dropout`, `freeze`, …).
//!
//! Every distribution maps to an internal coordinate the samplers work in: numeric ones to a
//! real number (the logarithm for log scales; integers and stepped floats are rounded to their
//! grid after sampling), categorical ones to the index of the choice.

use std::collections::BTreeMap;

use rand::Rng;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::SearchError;

/// One parameter's distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Distribution {
    /// Uniform in `[low, high]`; with `step`, on the grid `low + k·step`.
    Uniform {
        low: f64,
        high: f64,
        /// Grid spacing. Default none (continuous).
        #[serde(default)]
        step: Option<f64>,
    },
    /// Log-uniform in `[low, high]`, `0 < low < high` (learning rates, weight decay).
    LogUniform { low: f64, high: f64 },
    /// Integers `low, low + step, …, ≤ high`; `log: true` samples them log-uniformly
    /// (`low ≥ 1`, `step` 1).
    Int {
        low: i64,
        high: i64,
        /// Default 1.
        #[serde(default = "one")]
        step: i64,
        /// Default false.
        #[serde(default)]
        log: bool,
    },
    /// One of `choices`: strings, numbers, booleans, `null` or objects (e.g. whole
    /// `optimizer` blocks).
    Categorical { choices: Vec<Value> },
}

fn one() -> i64 {
    1
}

/// A sampled value in the sampler's coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Coord {
    /// Numeric: the value, or its natural logarithm on a log scale.
    Real(f64),
    /// Categorical: the choice's index.
    Index(usize),
}

impl Distribution {
    /// Checks the bounds, naming the parameter.
    pub fn validate(&self, name: &str) -> Result<(), SearchError> {
        let bad = |message: String| {
            Err(SearchError::Space {
                param: name.to_owned(),
                message,
            })
        };
        match self {
            Distribution::Uniform { low, high, step } => {
                if !(low.is_finite() && high.is_finite() && low < high) {
                    return bad(format!("need finite low < high, got [{low}, {high}]"));
                }
                if let Some(s) = step
                    && !(s.is_finite() && *s > 0.0 && *s <= high - low)
                {
                    return bad(format!("step: expected (0, high − low], got {s}"));
                }
            }
            Distribution::LogUniform { low, high } => {
                if !(low.is_finite() && high.is_finite() && *low > 0.0 && low < high) {
                    return bad(format!("need 0 < low < high, got [{low}, {high}]"));
                }
            }
            Distribution::Int {
                low,
                high,
                step,
                log,
            } => {
                if low >= high {
                    return bad(format!("need low < high, got [{low}, {high}]"));
                }
                if *step < 1 {
                    return bad(format!("step: expected ≥ 1, got {step}"));
                }
                if *log && (*low < 1 || *step != 1) {
                    return bad("log: needs low ≥ 1 and step 1".into());
                }
            }
            Distribution::Categorical { choices } => {
                if choices.is_empty() {
                    return bad("choices: give at least one".into());
                }
                for (i, c) in choices.iter().enumerate() {
                    if choices[..i].contains(c) {
                        return bad(format!("choices: {c} is listed twice"));
                    }
                }
            }
        }
        Ok(())
    }

    /// Whether the sampler coordinate is an index.
    pub fn is_categorical(&self) -> bool {
        matches!(self, Distribution::Categorical { .. })
    }

    /// `int`, `float` or `categorical`: the `kind` of the trials table's params.
    pub fn kind_label(&self) -> &'static str {
        match self {
            Distribution::Uniform { .. } | Distribution::LogUniform { .. } => "float",
            Distribution::Int { .. } => "int",
            Distribution::Categorical { .. } => "categorical",
        }
    }

    /// Bounds of the real coordinate (integers widened by half a step each side, so that
    /// each integer owns an equal share), or `None` for categoricals.
    pub fn real_bounds(&self) -> Option<(f64, f64)> {
        match *self {
            Distribution::Uniform { low, high, step } => {
                let h = step.map_or(0.0, |s| s / 2.0);
                Some((low - h, high + h))
            }
            Distribution::LogUniform { low, high } => Some((low.ln(), high.ln())),
            Distribution::Int {
                low,
                high,
                step,
                log,
            } => {
                if log {
                    Some(((low as f64 - 0.5).ln(), (high as f64 + 0.5).ln()))
                } else {
                    let h = step as f64 / 2.0;
                    Some((low as f64 - h, self.int_top() as f64 + h))
                }
            }
            Distribution::Categorical { .. } => None,
        }
    }

    /// The number of choices (categoricals).
    pub fn n_choices(&self) -> usize {
        match self {
            Distribution::Categorical { choices } => choices.len(),
            _ => 0,
        }
    }

    fn int_top(&self) -> i64 {
        match *self {
            Distribution::Int {
                low, high, step, ..
            } => low + (high - low) / step * step,
            _ => 0,
        }
    }

    /// Snaps a coordinate to a legal one (rounding to the integer or step grid, clamping).
    pub fn snap(&self, c: Coord) -> Coord {
        match (self, c) {
            (Distribution::Categorical { choices }, Coord::Index(i)) => {
                Coord::Index(i.min(choices.len() - 1))
            }
            (Distribution::Categorical { .. }, Coord::Real(x)) => {
                Coord::Index(x.round().max(0.0) as usize)
            }
            (_, Coord::Index(i)) => self.snap(Coord::Real(i as f64)),
            (Distribution::Uniform { low, high, step }, Coord::Real(x)) => {
                let x = match step {
                    Some(s) => {
                        let k = ((x - low) / s).round().max(0.0);
                        (low + k * s).min(low + ((high - low) / s).floor() * s)
                    }
                    None => x.clamp(*low, *high),
                };
                Coord::Real(x.clamp(*low, *high))
            }
            (Distribution::LogUniform { low, high }, Coord::Real(x)) => {
                Coord::Real(x.clamp(low.ln(), high.ln()))
            }
            (Distribution::Int { low, step, log, .. }, Coord::Real(x)) => {
                let v = if *log { x.exp() } else { x };
                let k = ((v - *low as f64) / *step as f64).round().max(0.0) as i64;
                let n = (low + k * step).clamp(*low, self.int_top());
                Coord::Real(if *log { (n as f64).ln() } else { n as f64 })
            }
        }
    }

    /// A uniform draw (in the distribution's own measure: log-uniform for log scales).
    pub fn sample_uniform(&self, rng: &mut impl Rng) -> Coord {
        match self.real_bounds() {
            Some((lo, hi)) => self.snap(Coord::Real(rng.random_range(lo..hi))),
            None => Coord::Index(rng.random_range(0..self.n_choices())),
        }
    }

    /// The JSON value of a coordinate (what goes into the `train` params).
    pub fn value(&self, c: Coord) -> Value {
        match (self, self.snap(c)) {
            (Distribution::Categorical { choices }, Coord::Index(i)) => choices[i].clone(),
            (Distribution::Uniform { .. }, Coord::Real(x)) => Value::from(x),
            (Distribution::LogUniform { .. }, Coord::Real(x)) => Value::from(x.exp()),
            (Distribution::Int { log, .. }, Coord::Real(x)) => {
                Value::from((if *log { x.exp() } else { x }).round() as i64)
            }
            _ => Value::Null,
        }
    }

    /// The coordinate of a JSON value (reading back a trials table), if it belongs here.
    pub fn coord_of(&self, v: &Value) -> Option<Coord> {
        match self {
            Distribution::Categorical { choices } => {
                choices.iter().position(|c| c == v).map(Coord::Index)
            }
            Distribution::Uniform { .. } => v.as_f64().map(Coord::Real),
            Distribution::LogUniform { .. } => {
                v.as_f64().filter(|x| *x > 0.0).map(|x| Coord::Real(x.ln()))
            }
            Distribution::Int { log, .. } => {
                let x = v.as_f64()?;
                Some(Coord::Real(if *log { x.ln() } else { x }))
            }
        }
    }

    /// Evenly spaced grid points (`points` per continuous axis; every integer or choice when
    /// there are at most `points` of them).
    pub fn grid(&self, points: usize) -> Vec<Coord> {
        let points = points.max(1);
        match *self {
            Distribution::Categorical { ref choices } => {
                (0..choices.len()).map(Coord::Index).collect()
            }
            Distribution::Int {
                low,
                step,
                log: false,
                ..
            } => {
                let n = ((self.int_top() - low) / step + 1) as usize;
                if n <= points {
                    (0..n)
                        .map(|k| Coord::Real((low + k as i64 * step) as f64))
                        .collect()
                } else {
                    self.spaced(points)
                }
            }
            Distribution::Uniform {
                low,
                high,
                step: Some(s),
            } => {
                let n = ((high - low) / s).floor() as usize + 1;
                if n <= points {
                    (0..n).map(|k| Coord::Real(low + k as f64 * s)).collect()
                } else {
                    self.spaced(points)
                }
            }
            _ => self.spaced(points),
        }
    }

    fn spaced(&self, points: usize) -> Vec<Coord> {
        let (lo, hi) = match *self {
            Distribution::Uniform { low, high, .. } => (low, high),
            Distribution::LogUniform { low, high } => (low.ln(), high.ln()),
            Distribution::Int { low, high, log, .. } => {
                if log {
                    ((low as f64).ln(), (high as f64).ln())
                } else {
                    (low as f64, high as f64)
                }
            }
            Distribution::Categorical { .. } => (0.0, 0.0),
        };
        let mut out: Vec<Coord> = (0..points)
            .map(|k| {
                let t = if points == 1 {
                    0.5
                } else {
                    k as f64 / (points - 1) as f64
                };
                self.snap(Coord::Real(lo + t * (hi - lo)))
            })
            .collect();
        out.dedup();
        out
    }
}

/// The whole space: parameter path → distribution, in path order.
pub type Space = BTreeMap<String, Distribution>;

/// One trial's parameters: path → JSON value.
pub type ParamValues = BTreeMap<String, Value>;

/// Sets `path` (dot-separated keys) in a `train` params object, creating missing objects on
/// the way. Fails, naming the parameter, where a key on the way holds a non-object.
pub fn set_path(root: &mut Value, path: &str, value: Value) -> Result<(), SearchError> {
    let mut cur = root;
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(SearchError::Space {
            param: path.to_owned(),
            message: "empty key in the path".into(),
        });
    }
    for (i, key) in keys.iter().enumerate() {
        if cur.is_null() {
            *cur = Value::Object(serde_json::Map::new());
        }
        let Value::Object(map) = cur else {
            return Err(SearchError::Space {
                param: path.to_owned(),
                message: format!(
                    "`{}` is not an object in the train params",
                    keys[..i].join(".")
                ),
            });
        };
        if i + 1 == keys.len() {
            map.insert((*key).to_owned(), value);
            return Ok(());
        }
        cur = map
            .entry((*key).to_owned())
            .or_insert_with(|| Value::Object(serde_json::Map::new()));
    }
    Ok(())
}

/// A JSON value as a number for plots and importance: numbers as they are, booleans as 0/1,
/// anything else `None` (categoricals use their index instead).
pub fn numeric(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::Bool(b) => Some(f64::from(u8::from(*b))),
        _ => None,
    }
}

/// A JSON value as a short label: strings without quotes, other values as JSON.
pub fn label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn int_and_log_values_stay_on_their_grid() {
        let d = Distribution::Int {
            low: 8,
            high: 64,
            step: 8,
            log: false,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..200 {
            let v = d.value(d.sample_uniform(&mut rng)).as_i64().unwrap();
            assert!((8..=64).contains(&v) && v % 8 == 0, "{v}");
        }
        let l = Distribution::LogUniform {
            low: 1e-5,
            high: 1e-2,
        };
        for _ in 0..200 {
            let v = l.value(l.sample_uniform(&mut rng)).as_f64().unwrap();
            assert!((1e-5..=1e-2).contains(&v), "{v}");
        }
        assert_eq!(d.grid(10).len(), 8);
        assert_eq!(l.grid(4).len(), 4);
        let c = l.coord_of(&Value::from(1e-3)).unwrap();
        assert!((l.value(c).as_f64().unwrap() - 1e-3).abs() < 1e-12);
    }

    #[test]
    fn paths_create_objects_and_name_the_param() {
        let mut v = serde_json::json!({"epochs": 3, "plateau": 1});
        set_path(&mut v, "optimizer.lr", Value::from(0.1)).unwrap();
        assert_eq!(v["optimizer"]["lr"], 0.1);
        let e = set_path(&mut v, "plateau.factor", Value::from(0.5)).unwrap_err();
        assert!(e.to_string().contains("plateau.factor"), "{e}");
        let bad = Distribution::LogUniform {
            low: 0.0,
            high: 1.0,
        };
        assert!(
            bad.validate("optimizer.lr")
                .unwrap_err()
                .to_string()
                .contains("optimizer.lr")
        );
    }
}
