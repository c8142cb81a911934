//! Loading weights (torchvision `.pth` state dicts, safetensors) and saving checkpoints.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use crate::TrainError;
use crate::model::{InputKind, ModelConfig, ResNet, Role};

/// Which tensors a weights file must provide.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadScope {
    /// Every backbone tensor (an `ImageNet` classifier's `fc.weight` / `fc.bias` are ignored);
    /// the head keeps its initialisation.
    Backbone,
    /// Every tensor, head included (a checkpoint of this crate).
    Full,
}

/// What a load did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Tensors copied from the file.
    pub loaded: usize,
    /// File entries not used (an `ImageNet` classifier's `fc.*`).
    pub ignored: Vec<String>,
    /// Whether `conv1.weight` was widened from 3 to 4 input channels.
    pub widened_conv1: bool,
}

/// Reads every tensor of a `.safetensors` or PyTorch (`.pth`, `.pt`, `.bin`) file, keyed by
/// name. A PyTorch file holding `{"state_dict": …}` or `{"model": …}` is looked into.
pub fn read_tensors(path: &Path) -> Result<BTreeMap<String, Tensor>, TrainError> {
    let err = |e: candle_core::Error| TrainError::Weights {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    if ext == "safetensors" {
        let map: HashMap<String, Tensor> =
            candle_core::safetensors::load(path, &Device::Cpu).map_err(err)?;
        return Ok(map.into_iter().collect());
    }
    let mut all = candle_core::pickle::read_all(path).map_err(err)?;
    if all.is_empty() {
        for key in ["state_dict", "model"] {
            if let Ok(v) = candle_core::pickle::read_all_with_key(path, Some(key))
                && !v.is_empty()
            {
                all = v;
                break;
            }
        }
    }
    if all.is_empty() {
        return Err(TrainError::Weights {
            path: path.to_owned(),
            message: "no tensors found (expected a state dict)".into(),
        });
    }
    Ok(all.into_iter().collect())
}

/// Copies `tensors` into `model`. Every required tensor must be present with the model's
/// shape; otherwise the error lists every missing, mismatched and unexpected name. An RGB
/// `conv1.weight` (3 input channels) loads into an RGB-D model with the 4th channel set to
/// the mean of the RGB filters.
pub fn load_into(
    model: &ResNet,
    tensors: &BTreeMap<String, Tensor>,
    scope: LoadScope,
    source: &Path,
) -> Result<LoadReport, TrainError> {
    let mut report = LoadReport::default();
    let mut missing = Vec::new();
    let mut mismatched = Vec::new();
    let mut plan: Vec<(String, Tensor)> = Vec::new();
    let rgbd = model.config().input == InputKind::Rgbd;
    for spec in model.specs() {
        if scope == LoadScope::Backbone && spec.is_head() {
            continue;
        }
        let Some(t) = tensors.get(&spec.name) else {
            missing.push(spec.name.clone());
            continue;
        };
        let dims = t.dims().to_vec();
        if spec.role == Role::Counter {
            if t.elem_count() == 1 {
                plan.push((spec.name.clone(), t.clone()));
            } else {
                mismatched.push(format!("{} (file {dims:?}, model [])", spec.name));
            }
            continue;
        }
        if dims == spec.shape {
            plan.push((spec.name.clone(), t.clone()));
        } else if rgbd
            && spec.name == "conv1.weight"
            && dims.len() == 4
            && dims[1] == 3
            && spec.shape[1] == 4
            && dims[0] == spec.shape[0]
            && dims[2..] == spec.shape[2..]
        {
            let t = t.to_dtype(DType::F32)?;
            let mean = t.mean_keepdim(1)?;
            plan.push((spec.name.clone(), Tensor::cat(&[&t, &mean], 1)?));
            report.widened_conv1 = true;
        } else {
            mismatched.push(format!(
                "{} (file {dims:?}, model {:?})",
                spec.name, spec.shape
            ));
        }
    }
    let known: std::collections::BTreeSet<&str> =
        model.specs().iter().map(|s| s.name.as_str()).collect();
    let mut unexpected = Vec::new();
    for name in tensors.keys() {
        let head = name.starts_with("fc.");
        if known.contains(name.as_str()) && !(head && scope == LoadScope::Backbone) {
            continue;
        }
        if head && scope == LoadScope::Backbone {
            report.ignored.push(name.clone());
        } else {
            unexpected.push(name.clone());
        }
    }
    if !missing.is_empty() || !mismatched.is_empty() || !unexpected.is_empty() {
        return Err(TrainError::WeightNames {
            path: source.to_owned(),
            missing,
            mismatched,
            unexpected,
        });
    }
    for (name, t) in plan {
        if name.ends_with(".num_batches_tracked") {
            let v = t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?[0];
            model.set_counter(&name, v as i64);
        } else {
            let v = &model.vars()[&name];
            v.set(
                &t.to_dtype(DType::F32)?
                    .to_device(model.device())?
                    .contiguous()?,
            )?;
        }
        report.loaded += 1;
    }
    Ok(report)
}

/// Loads a weights file (see [`read_tensors`], [`load_into`]).
pub fn load_file(model: &ResNet, path: &Path, scope: LoadScope) -> Result<LoadReport, TrainError> {
    let tensors = read_tensors(path)?;
    load_into(model, &tensors, scope, path)
}

/// File names of a checkpoint inside its folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "model.json";

/// Writes `dir/model.safetensors` (torchvision names; counters as i64) and `dir/model.json`.
pub fn save_checkpoint(model: &ResNet, dir: &Path) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(TrainError::io("creating", dir))?;
    let tensors: HashMap<String, Tensor> = model.state_dict()?.into_iter().collect();
    let tmp = dir.join(".model.safetensors.tmp");
    candle_core::safetensors::save(&tensors, &tmp)?;
    std::fs::rename(&tmp, dir.join(WEIGHTS_FILE)).map_err(TrainError::io("renaming", &tmp))?;
    let json = serde_json::to_string_pretty(model.config()).expect("config serialises");
    std::fs::write(dir.join(CONFIG_FILE), json).map_err(TrainError::io("writing", dir))?;
    Ok(())
}

/// Reads `dir/model.json` and builds the model from `dir/model.safetensors`.
pub fn load_checkpoint(dir: &Path, device: &Device) -> Result<ResNet, TrainError> {
    let cfg = read_config(dir)?;
    let model = ResNet::new(&cfg, device, 0)?;
    load_file(&model, &dir.join(WEIGHTS_FILE), LoadScope::Full)?;
    Ok(model)
}

/// Reads `dir/model.json`.
pub fn read_config(dir: &Path) -> Result<ModelConfig, TrainError> {
    let p: PathBuf = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&p).map_err(TrainError::io("reading", &p))?;
    serde_json::from_str(&text).map_err(|e| TrainError::Config(format!("{}: {e}", p.display())))
}
