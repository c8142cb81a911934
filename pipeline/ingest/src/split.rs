//! Train/validation splits of scenes into [`SplitRecord`]s.
//!
//! The unit of a split is the scene ([`Scheme::ImageWise`]) or the object
//! ([`Scheme::ObjectWise`]: every scene of an object lands in the same subset). Units are
//! taken in sorted order and shuffled by a Fisher–Yates shuffle driven by ChaCha8 seeded with
//! `seed` (drawing indices from `next_u64` directly, so the result depends only on the seed and
//! the input, not on the `rand` version).
//!
//! - [`kfold`]: units go, in shuffled order, to the fold with the fewest scenes so far (ties:
//!   lowest fold), which balances folds by scenes even when objects have different numbers of
//!   views. For each fold f = 0..k every scene gets one record: `val` when its unit is in fold f,
//!   else `train`. Scheme name `<image_wise|object_wise>_<k>fold`, e.g. `object_wise_5fold`.
//! - [`holdout`]: shuffled units go to `val` while `val` holds fewer than
//!   round(`val_fraction` · scenes) scenes, the rest to `train`; fold 0, scheme name
//!   `<image_wise|object_wise>_holdout`.
//!
//! Records come fold by fold, each in input order.

use std::collections::BTreeMap;
use std::fmt;

use grasp_schema::SplitRecord;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// The unit of a split: the `scheme` of a `split` stage.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[schemars(rename = "SplitScheme")]
pub enum Scheme {
    /// Each scene on its own (also spelt `image-wise` or `image`).
    #[serde(alias = "image-wise", alias = "image")]
    ImageWise,
    /// All scenes of an object together: no object in two subsets (also spelt `object-wise`
    /// or `object`).
    #[default]
    #[serde(alias = "object-wise", alias = "object")]
    ObjectWise,
}

impl Scheme {
    /// `image_wise` or `object_wise` (the serde name).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::ImageWise => "image_wise",
            Scheme::ObjectWise => "object_wise",
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The split unit of each scene and the distinct units in shuffled order with their scene counts.
fn shuffled_units(
    scenes: &[(String, String)],
    scheme: Scheme,
    seed: u64,
) -> (Vec<&str>, Vec<(&str, usize)>) {
    let unit_of: Vec<&str> = scenes
        .iter()
        .map(|(scene, object)| match scheme {
            Scheme::ImageWise => scene.as_str(),
            Scheme::ObjectWise => object.as_str(),
        })
        .collect();
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for &u in &unit_of {
        *counts.entry(u).or_default() += 1;
    }
    let mut units: Vec<(&str, usize)> = counts.into_iter().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in (1..units.len()).rev() {
        // Index in 0..=i from the high bits of a 128-bit product (bias below 2^-50 here).
        let j = ((u128::from(rng.next_u64()) * (i as u128 + 1)) >> 64) as usize;
        units.swap(i, j);
    }
    (unit_of, units)
}

/// K-fold split of `(scene_id, object_id)` pairs, see the module docs.
///
/// # Panics
/// When `k < 2`.
pub fn kfold(scenes: &[(String, String)], scheme: Scheme, k: usize, seed: u64) -> Vec<SplitRecord> {
    assert!(k >= 2, "k-fold needs k >= 2, got {k}");
    let (unit_of, units) = shuffled_units(scenes, scheme, seed);
    let mut load = vec![0usize; k];
    let mut fold_of: BTreeMap<&str, usize> = BTreeMap::new();
    for (unit, count) in units {
        let (f, _) = load
            .iter()
            .enumerate()
            .min_by_key(|&(i, &l)| (l, i))
            .expect("k >= 2");
        load[f] += count;
        fold_of.insert(unit, f);
    }
    let name = format!("{}_{k}fold", scheme.name());
    let mut out = Vec::with_capacity(scenes.len() * k);
    for fold in 0..k {
        for ((scene_id, _), unit) in scenes.iter().zip(&unit_of) {
            out.push(SplitRecord {
                scene_id: scene_id.clone(),
                scheme: name.clone(),
                fold: u32::try_from(fold).expect("k fits u32"),
                subset: if fold_of[unit] == fold {
                    "val"
                } else {
                    "train"
                }
                .to_owned(),
            });
        }
    }
    out
}

/// Holdout split of `(scene_id, object_id)` pairs, see the module docs.
///
/// # Panics
/// When `val_fraction` is not in [0, 1].
pub fn holdout(
    scenes: &[(String, String)],
    scheme: Scheme,
    val_fraction: f64,
    seed: u64,
) -> Vec<SplitRecord> {
    assert!(
        (0.0..=1.0).contains(&val_fraction),
        "val_fraction must be in [0, 1], got {val_fraction}"
    );
    let (unit_of, units) = shuffled_units(scenes, scheme, seed);
    let target = (val_fraction * scenes.len() as f64).round() as usize;
    let mut val_count = 0;
    let mut in_val: BTreeMap<&str, bool> = BTreeMap::new();
    for (unit, count) in units {
        let val = val_count < target;
        if val {
            val_count += count;
        }
        in_val.insert(unit, val);
    }
    let name = format!("{}_holdout", scheme.name());
    scenes
        .iter()
        .zip(&unit_of)
        .map(|((scene_id, _), unit)| SplitRecord {
            scene_id: scene_id.clone(),
            scheme: name.clone(),
            fold: 0,
            subset: if in_val[unit] { "val" } else { "train" }.to_owned(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{HashMap, HashSet};

    /// 40 scenes of 7 objects with uneven view counts.
    fn scenes() -> Vec<(String, String)> {
        (0..40)
            .map(|i| (format!("scene{i:02}"), format!("obj{}", (i * i) % 7)))
            .collect()
    }

    #[test]
    fn object_wise_never_splits_an_object() {
        let s = scenes();
        let object: HashMap<&str, &str> = s.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        for rec_set in [
            kfold(&s, Scheme::ObjectWise, 5, 7),
            holdout(&s, Scheme::ObjectWise, 0.3, 7),
        ] {
            let mut subset_of: HashMap<(u32, &str), &str> = HashMap::new();
            for r in &rec_set {
                let o = object[r.scene_id.as_str()];
                let prev = subset_of.insert((r.fold, o), r.subset.as_str());
                assert!(
                    prev.is_none_or(|p| p == r.subset),
                    "object {o} in two subsets of fold {}",
                    r.fold
                );
            }
        }
    }

    #[test]
    fn kfold_covers_each_scene_once_as_val() {
        let s = scenes();
        for scheme in [Scheme::ImageWise, Scheme::ObjectWise] {
            let recs = kfold(&s, scheme, 5, 1);
            assert_eq!(recs.len(), s.len() * 5);
            let mut val_times: HashMap<&str, usize> = HashMap::new();
            for r in &recs {
                assert_eq!(r.scheme, format!("{}_5fold", scheme.name()));
                if r.subset == "val" {
                    *val_times.entry(r.scene_id.as_str()).or_default() += 1;
                }
            }
            assert_eq!(val_times.len(), s.len());
            assert!(val_times.values().all(|&n| n == 1));
        }
        // Image-wise folds are balanced: 40 scenes / 5 folds = 8 each.
        let recs = kfold(&s, Scheme::ImageWise, 5, 1);
        for f in 0..5 {
            let n = recs
                .iter()
                .filter(|r| r.fold == f && r.subset == "val")
                .count();
            assert_eq!(n, 8);
        }
    }

    #[test]
    fn seeded_determinism() {
        let s = scenes();
        assert_eq!(
            kfold(&s, Scheme::ImageWise, 5, 42),
            kfold(&s, Scheme::ImageWise, 5, 42)
        );
        assert_eq!(
            holdout(&s, Scheme::ObjectWise, 0.2, 42),
            holdout(&s, Scheme::ObjectWise, 0.2, 42)
        );
        assert_ne!(
            kfold(&s, Scheme::ImageWise, 5, 42),
            kfold(&s, Scheme::ImageWise, 5, 43)
        );
        // Input order does not change the assignment of a scene.
        let mut rev = s.clone();
        rev.reverse();
        let a: HashSet<(String, u32, String)> = kfold(&s, Scheme::ObjectWise, 3, 9)
            .into_iter()
            .map(|r| (r.scene_id, r.fold, r.subset))
            .collect();
        let b: HashSet<(String, u32, String)> = kfold(&rev, Scheme::ObjectWise, 3, 9)
            .into_iter()
            .map(|r| (r.scene_id, r.fold, r.subset))
            .collect();
        assert_eq!(a, b);
    }

    #[test]
    fn holdout_fraction() {
        let s = scenes();
        let recs = holdout(&s, Scheme::ImageWise, 0.25, 3);
        assert_eq!(recs.iter().filter(|r| r.subset == "val").count(), 10);
        assert!(
            recs.iter()
                .all(|r| r.fold == 0 && r.scheme == "image_wise_holdout")
        );
        assert!(
            holdout(&s, Scheme::ImageWise, 0.0, 3)
                .iter()
                .all(|r| r.subset == "train")
        );
        assert!(
            holdout(&s, Scheme::ObjectWise, 1.0, 3)
                .iter()
                .all(|r| r.subset == "val")
        );
    }

    /// Every scheme round-trips through YAML under its name; the older spellings still parse.
    #[test]
    fn scheme_names_round_trip_through_yaml() {
        for scheme in [Scheme::ImageWise, Scheme::ObjectWise] {
            let yaml = serde_yaml_ng::to_string(&scheme).unwrap();
            assert_eq!(yaml.trim_end(), scheme.name());
            assert_eq!(scheme.to_string(), scheme.name());
            assert_eq!(serde_yaml_ng::from_str::<Scheme>(&yaml).unwrap(), scheme);
            assert_eq!(
                serde_json::to_value(scheme).unwrap(),
                serde_json::json!(scheme.name())
            );
        }
        for (alias, scheme) in [
            ("image-wise", Scheme::ImageWise),
            ("image", Scheme::ImageWise),
            ("object-wise", Scheme::ObjectWise),
            ("object", Scheme::ObjectWise),
        ] {
            assert_eq!(serde_yaml_ng::from_str::<Scheme>(alias).unwrap(), scheme);
        }
        let err = serde_yaml_ng::from_str::<Scheme>("pixel").unwrap_err();
        assert!(err.to_string().contains("unknown variant `pixel`"), "{err}");
    }
}
