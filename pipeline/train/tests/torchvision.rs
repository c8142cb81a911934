//! Weight loading against PyTorch: fixtures made by `tests/fixtures/make_fixtures.py` with
//! torchvision's own `ResNet` blocks.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use grasp_train::model::{Arch, BlockKind, CustomArch, InputKind, Mode, ModelConfig, ResNet};
use grasp_train::ops::{self, Kernels};
use grasp_train::weights::{self, LoadScope};
use grasp_train::{TrainError, load_file};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn tiny(block: BlockKind, input: InputKind, dropout: f64) -> ModelConfig {
    ModelConfig {
        arch: Arch::Custom(CustomArch {
            block,
            layers: [2, 1, 1, 1],
            planes: 4,
        }),
        input,
        image_size: 48,
        head_hidden: 16,
        dropout,
        ..ModelConfig::default()
    }
}

fn io(name: &str) -> BTreeMap<String, Tensor> {
    candle_core::safetensors::load(fixture(name), &Device::Cpu)
        .unwrap()
        .into_iter()
        .collect()
}

fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar()
        .unwrap()
}

fn check_fixture(block: BlockKind, weights_file: &str, io_file: &str) {
    let io = io(io_file);
    for kernels in [Kernels::Fused, Kernels::Reference] {
        // Evaluation mode.
        let mut m = ResNet::new(&tiny(block, InputKind::Rgb, 0.0), &Device::Cpu, 1).unwrap();
        m.set_kernels(kernels);
        let r = load_file(&m, &fixture(weights_file), LoadScope::Full).unwrap();
        assert_eq!(r.loaded, m.specs().len());
        let out = m.forward(&io["input"], Mode::Eval).unwrap();
        let d = max_diff(&out, &io["out_eval"]);
        assert!(d < 1e-4, "{block:?} {kernels:?} eval: max diff {d}");

        // Training mode (dropout 0): outputs, gradients and running statistics.
        let out = m.forward(&io["input"], Mode::Train).unwrap();
        let d = max_diff(&out, &io["out_train"]);
        assert!(d < 1e-4, "{block:?} {kernels:?} train: max diff {d}");
        // Gradients through the fused kernels only: Candle's own conv2d backward (the reference
        // kernels) takes the output padding of both axes from the height, which fails on this
        // non-square input (the ops unit tests compare the two on shapes it handles).
        if kernels == Kernels::Fused {
            let loss = (&out * &io["loss_weights"]).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            for name in [
                "conv1.weight",
                "bn1.weight",
                "layer1.0.conv1.weight",
                "layer2.0.downsample.0.weight",
                "fc.0.weight",
                "fc.3.bias",
            ] {
                let g = grads.get(&m.vars()[name]).unwrap();
                let want = &io[&format!("grad.{name}")];
                let scale = want
                    .abs()
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .max(0)
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    .max(1.0);
                let d = max_diff(g, want) / scale;
                assert!(d < 1e-4, "{block:?} {kernels:?} grad {name}: rel diff {d}");
            }
        }
        for name in [
            "bn1.running_mean",
            "bn1.running_var",
            "layer4.0.bn2.running_var",
        ] {
            let d = max_diff(m.vars()[name].as_tensor(), &io[&format!("after.{name}")]);
            assert!(d < 1e-5, "{block:?} {kernels:?} {name}: {d}");
        }
        let tracked = io["after.bn1.num_batches_tracked"]
            .to_dtype(DType::F64)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap();
        assert_eq!(m.counters()["bn1.num_batches_tracked"], tracked as i64);

        // RGB-D: conv1 widened from the RGB weights (backbone-only load keeps the head random,
        // so load the head from the same file afterwards through a full RGB model's tensors).
        let m4 = ResNet::new(&tiny(block, InputKind::Rgbd, 0.0), &Device::Cpu, 1).unwrap();
        let tensors = weights::read_tensors(&fixture(weights_file)).unwrap();
        let r =
            weights::load_into(&m4, &tensors, LoadScope::Full, Path::new(weights_file)).unwrap();
        assert!(r.widened_conv1);
        let out = m4.forward(&io["input_rgbd"], Mode::Eval).unwrap();
        let d = max_diff(&out, &io["out_eval_rgbd"]);
        assert!(d < 1e-4, "{block:?} rgbd: max diff {d}");
    }
}

#[test]
fn tiny_basic_pth_matches_pytorch() {
    check_fixture(
        BlockKind::Basic,
        "tiny_basic.pth",
        "tiny_basic_io.safetensors",
    );
}

#[test]
fn tiny_bottleneck_safetensors_matches_pytorch() {
    check_fixture(
        BlockKind::Bottleneck,
        "tiny_bottleneck.safetensors",
        "tiny_bottleneck_io.safetensors",
    );
}

#[test]
fn resnet50_names_and_shapes_are_torchvisions() {
    let want = std::fs::read_to_string(fixture("resnet50_names.txt")).unwrap();
    let m = ResNet::new(&ModelConfig::default(), &Device::Cpu, 0).unwrap();
    let mut got = String::new();
    for s in m.specs() {
        let dims: Vec<String> = s.shape.iter().map(ToString::to_string).collect();
        writeln!(got, "{}\t{}", s.name, dims.join(",")).unwrap();
    }
    assert_eq!(got, want, "ResNet-50 state dict differs from torchvision's");
    // 25.5 M parameters in the backbone + the head, as torchvision counts them.
    let n: usize = m.trainable(false).iter().map(|(_, v)| v.elem_count()).sum();
    assert_eq!(n, 23_508_032 + 2048 * 1024 + 1024 + 1024 * 5 + 5);
}

#[test]
fn resnet18_and_34_have_torchvision_shapes() {
    for (arch, tensors, params) in [
        (Arch::Resnet18, 124, 11_176_512usize),
        (Arch::Resnet34, 220, 21_284_672),
    ] {
        let cfg = ModelConfig {
            arch,
            ..ModelConfig::default()
        };
        let m = ResNet::new(&cfg, &Device::Cpu, 0).unwrap();
        assert_eq!(m.specs().len(), tensors, "{arch:?}");
        let backbone: usize = m
            .trainable(false)
            .iter()
            .filter(|(n, _)| !n.starts_with("fc."))
            .map(|(_, v)| v.elem_count())
            .sum();
        assert_eq!(backbone, params, "{arch:?}");
        assert_eq!(m.specs()[0].shape, vec![64, 3, 7, 7]);
    }
}

#[test]
fn wrong_weights_list_every_bad_name() {
    let m = ResNet::new(
        &tiny(BlockKind::Bottleneck, InputKind::Rgb, 0.0),
        &Device::Cpu,
        0,
    )
    .unwrap();
    // The basic-block fixture in a bottleneck model: missing conv3s, mismatched shapes.
    let err = load_file(&m, &fixture("tiny_basic.pth"), LoadScope::Full).unwrap_err();
    let TrainError::WeightNames {
        missing,
        mismatched,
        unexpected,
        ..
    } = &err
    else {
        panic!("{err}");
    };
    assert!(
        missing.contains(&"layer1.0.conv3.weight".to_owned()),
        "{err}"
    );
    assert!(
        mismatched
            .iter()
            .any(|m| m.starts_with("layer1.0.conv1.weight")),
        "{err}"
    );
    assert!(unexpected.is_empty(), "{unexpected:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("missing") && msg.contains("layer1.0.bn3.running_var"),
        "{msg}"
    );
    // Nothing was copied: the model keeps its initialisation.
    let fresh = ResNet::new(
        &tiny(BlockKind::Bottleneck, InputKind::Rgb, 0.0),
        &Device::Cpu,
        0,
    )
    .unwrap();
    assert_eq!(
        max_diff(
            m.vars()["conv1.weight"].as_tensor(),
            fresh.vars()["conv1.weight"].as_tensor()
        ),
        0.0
    );
}

#[test]
fn backbone_scope_ignores_an_imagenet_classifier() {
    let m = ResNet::new(
        &tiny(BlockKind::Basic, InputKind::Rgb, 0.0),
        &Device::Cpu,
        0,
    )
    .unwrap();
    let mut tensors = weights::read_tensors(&fixture("tiny_basic.pth")).unwrap();
    tensors.retain(|k, _| !k.starts_with("fc."));
    tensors.insert(
        "fc.weight".into(),
        Tensor::zeros((1000, 32), DType::F32, &Device::Cpu).unwrap(),
    );
    tensors.insert(
        "fc.bias".into(),
        Tensor::zeros(1000, DType::F32, &Device::Cpu).unwrap(),
    );
    let head_before = m.vars()["fc.0.weight"].as_tensor().copy().unwrap();
    let r = weights::load_into(&m, &tensors, LoadScope::Backbone, Path::new("x.pth")).unwrap();
    assert_eq!(
        r.ignored,
        vec!["fc.bias".to_owned(), "fc.weight".to_owned()]
    );
    assert_eq!(
        max_diff(m.vars()["fc.0.weight"].as_tensor(), &head_before),
        0.0
    );
    // A full load of the same file fails, naming the head.
    let err = weights::load_into(&m, &tensors, LoadScope::Full, Path::new("x.pth")).unwrap_err();
    assert!(err.to_string().contains("fc.0.weight"), "{err}");
}

#[test]
fn checkpoint_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny(BlockKind::Basic, InputKind::Rgbd, 0.2);
    let m = ResNet::new(&cfg, &Device::Cpu, 5).unwrap();
    // Move the running statistics off their initial values.
    let x = Tensor::randn(0f32, 1.0, (2, 4, 48, 48), &Device::Cpu).unwrap();
    m.forward(&x, Mode::Train).unwrap();
    weights::save_checkpoint(&m, dir.path()).unwrap();
    let back = weights::load_checkpoint(dir.path(), &Device::Cpu).unwrap();
    assert_eq!(back.config(), &cfg);
    assert_eq!(back.counters(), m.counters());
    let a = m.forward(&x, Mode::Eval).unwrap();
    let b = back.forward(&x, Mode::Eval).unwrap();
    assert_eq!(max_diff(&a, &b), 0.0);
    let _ = ops::swap_nc(&x).unwrap();
}
