//! `grasp bench`: benchmarks whose last line is the headline figure, `<name>: <value> <unit>`.
//! Build with `--release` before quoting a figure.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(Debug, clap::Subcommand)]
pub enum BenchWhat {
    /// Exact rotated-rectangle IoU, pairs per second on one thread (reference: Shapely 2
    /// vectorised, `../shared/anchors/bench_iou.py`); also the GG-CNN raster IoU.
    Iou {
        /// Pairs for the exact IoU.
        #[arg(long, default_value_t = 1_000_000)]
        pairs: usize,
        /// Pairs for the raster IoU.
        #[arg(long, default_value_t = 10_000)]
        raster_pairs: usize,
        /// Timed repetitions; the median is reported.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Augmented samples per second on one thread: a 1024×1024 Jacquard-like view with 100
    /// grasps → a 224×224 RGB-D sample with labels (from decoded views, as the training loader
    /// uses it; also from scene rows, and the stage's cost per written copy).
    Augment {
        #[arg(long, default_value_t = 200)]
        samples: usize,
    },
    /// Jacquard views ingested per second on all cores (1024×1024 RGB, two float TIFFs, mask,
    /// grasps), with peak RSS.
    Ingest {
        /// A Jacquard root (default: the sample data's Jacquard folder).
        #[arg(long)]
        root: Option<PathBuf>,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Frames per second (640×480 RGB + depth + mask) on one core and on all cores (reference:
    /// PyBullet's `TinyRenderer` in `../shared/anchors/bench_pybullet_grasp.py`).
    Render {
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// Scene: `reference` (the anchor's plane, tube and camera), `reference-unshadowed`
        /// (the same without shadows, like `TinyRenderer`) or `default` (regolith, rocks, D435).
        #[arg(long, default_value = "reference")]
        scene: String,
    },
    /// Settled scenes per second (drop, settle, render) on one core and on all cores.
    Scene {
        #[arg(long, default_value_t = 20)]
        scenes: usize,
        /// As for `render`.
        #[arg(long, default_value = "reference")]
        scene: String,
    },
    /// Labelled grasp trials per second (the reference protocol on the reference scene) on one
    /// core and on all cores (reference: `../shared/anchors/bench_pybullet_grasp.py`).
    Trials {
        #[arg(long, default_value_t = 10)]
        scenes: usize,
        #[arg(long, default_value_t = 10)]
        trials_per_scene: u32,
        /// Simulate every step of every trial (no free-air fast-forward, no decided-outcome
        /// shortcuts): the reference's way of running the protocol.
        #[arg(long)]
        exact: bool,
        /// `reference` (the anchor's plane, tube and box gripper) or `realistic` (the
        /// quickstart's scenes: the `HiRISE` DEM, 6 rocks, the tube and the YCB banana, from the
        /// sample data; compare with the anchor's `--ground dem --rocks 6`).
        #[arg(long, default_value = "reference")]
        scene: String,
        /// On the realistic scene: `robotiq` (the 2F-85 URDF mapped to two pads, `label`'s
        /// `gripper_model: pads`), `robotiq-articulated` (its own linkage, `gripper_model:
        /// articulated`), `robotiq-multibody` (the same linkage as a reduced-coordinate
        /// multibody, measured beside it) or `box` (the reference's two-box gripper, the
        /// anchor's).
        #[arg(long, default_value = "robotiq")]
        gripper: String,
    },
    /// Each decided-outcome shortcut of the trial protocol against the exact protocol (every
    /// step simulated) on the same random trials: outcomes that agree, flips either way, and
    /// the speed of each. The headline is the agreement of the default (all shortcuts on).
    Shortcuts {
        #[arg(long, default_value_t = 64)]
        scenes: usize,
        #[arg(long, default_value_t = 32)]
        trials_per_scene: u32,
        /// As for `trials`.
        #[arg(long, default_value = "realistic")]
        scene: String,
        /// As for `trials`.
        #[arg(long, default_value = "robotiq")]
        gripper: String,
    },
    /// The gripper models against each other on the same random trials of the realistic
    /// scenes: the 2F-85 as two pads, articulated (impulse joints, the default) and as a
    /// multibody (at its 4 substeps, and at 10 and 2), each with the exact protocol and with
    /// the shortcuts, plus a noise-floor control; outcomes that agree and the speed of each.
    /// The headline is the articulated model's agreement with the pads (both exact).
    Models {
        #[arg(long, default_value_t = 64)]
        scenes: usize,
        #[arg(long, default_value_t = 32)]
        trials_per_scene: u32,
    },
    /// Training images per second (`SGD` step, `MSE` loss) and inference images per second,
    /// all cores (reference: `../shared/anchors/bench_torch_train.py`, PyTorch with oneDNN).
    Train {
        /// resnet18, resnet34 or resnet50.
        #[arg(long, default_value = "resnet50")]
        arch: String,
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Input side, pixels.
        #[arg(long, default_value_t = 224)]
        size: usize,
        /// Timed training steps (after one untimed).
        #[arg(long, default_value_t = 3)]
        steps: usize,
    },
    /// The heatmap query over a `matches`-like table of `--rows` rows (reference: `DuckDB`,
    /// `../shared/anchors/bench_heatmap_sql.py`), median of 5 runs.
    Sql {
        #[arg(long, default_value_t = 10_000_000)]
        rows: usize,
    },
}

fn bench_scene(name: &str) -> Result<grasp_sim::bench::BenchScene> {
    use grasp_sim::bench::BenchScene;
    Ok(match name {
        "reference" => BenchScene::Reference,
        "reference-unshadowed" => BenchScene::ReferenceUnshadowed,
        "default" => BenchScene::Default,
        other => anyhow::bail!(
            "unknown bench scene `{other}` (reference, reference-unshadowed, default)"
        ),
    })
}

/// The trials benchmarks' scene and gripper, by name.
fn trials_setup(scene: &str, gripper: &str) -> Result<grasp_trials::bench::BenchSetup> {
    use grasp_trials::bench::{BenchGripper, BenchSetup};
    let robotiq = match gripper {
        "robotiq" => BenchGripper::RobotiqPads,
        "robotiq-articulated" => BenchGripper::RobotiqArticulated,
        "robotiq-multibody" => BenchGripper::RobotiqMultibody,
        "box" => BenchGripper::Box,
        other => {
            anyhow::bail!(
                "unknown bench gripper `{other}` (robotiq, robotiq-articulated, robotiq-multibody, box)"
            )
        }
    };
    Ok(match scene {
        "reference" => BenchSetup::reference(),
        "realistic" => BenchSetup::realistic(&crate::sample_data_dir(), robotiq)?,
        other => anyhow::bail!("unknown trials bench scene `{other}` (reference, realistic)"),
    })
}

fn throughput_lines(
    out: &mut impl Write,
    what: &str,
    t: &grasp_sim::bench::Throughput,
) -> std::io::Result<()> {
    let cpu = t
        .one_core_per_cpu_s
        .map_or_else(String::new, |v| format!(", {v:.1} per CPU-second"));
    writeln!(
        out,
        "one core: {:.1} {what} per s{cpu} ({} items)",
        t.one_core_per_s, t.items
    )?;
    writeln!(
        out,
        "all cores ({} threads): {:.1} {what} per s",
        t.threads, t.all_cores_per_s
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub(crate) fn peak_rss_mib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<u64>()
        .ok()
        .map(|kb| kb / 1024)
}

pub fn bench(args: &BenchArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match &args.what {
        BenchWhat::Iou {
            pairs,
            raster_pairs,
            repeats,
        } => {
            let exact_pairs = grasp_geom::bench_pairs(*pairs, 42);
            let raster = grasp_geom::bench_pairs(*raster_pairs, 43);
            let mut exact_rates = Vec::new();
            let mut raster_rates = Vec::new();
            let mut checksum = 0.0;
            for _ in 0..(*repeats).max(1) {
                let t = Instant::now();
                let s: f64 = exact_pairs
                    .iter()
                    .map(|(a, b)| grasp_geom::iou_exact(a, b))
                    .sum();
                exact_rates.push(exact_pairs.len() as f64 / t.elapsed().as_secs_f64());
                checksum = std::hint::black_box(s);
                let t = Instant::now();
                let r: f64 = raster
                    .iter()
                    .map(|(a, b)| grasp_geom::iou_raster(a, b, None))
                    .sum();
                raster_rates.push(raster.len() as f64 / t.elapsed().as_secs_f64());
                std::hint::black_box(r);
            }
            writeln!(
                out,
                "mean exact IoU over {} pairs: {:.5}",
                exact_pairs.len(),
                checksum / exact_pairs.len() as f64
            )?;
            writeln!(out, "iou_raster: {:.0} pairs per s", median(raster_rates))?;
            writeln!(out, "iou_exact: {:.0} pairs per s", median(exact_rates))?;
        }
        BenchWhat::Augment { samples } => {
            let r =
                grasp_augment::bench_augment(*samples, &grasp_augment::AugmentConfig::default());
            let cpu = |v: Option<f64>| {
                v.map_or_else(String::new, |v| format!(" ({v:.1} per CPU-second)"))
            };
            writeln!(
                out,
                "from scene rows (PNG + depth decode included): {:.1} per s{}",
                r.from_records_per_s,
                cpu(r.from_records_per_cpu_s)
            )?;
            writeln!(
                out,
                "stage copy (augment + PNG encode): {:.1} per s{}",
                r.stage_copy_per_s,
                cpu(r.stage_copy_per_cpu_s)
            )?;
            writeln!(out, "decoded view → sample{}", cpu(r.decoded_per_cpu_s))?;
            writeln!(out, "augment: {:.1} samples per s", r.decoded_per_s)?;
        }
        BenchWhat::Ingest { root, repeats } => {
            let root = root.clone().unwrap_or_else(|| {
                crate::sample_data_dir().join("jacquard/Jacquard_Samples/Samples")
            });
            let threads = rayon::current_num_threads();
            let r = grasp_ingest::bench_jacquard(&root, *repeats)
                .with_context(|| format!("ingesting {}", root.display()))?;
            writeln!(
                out,
                "{} views in {:.2} s on {threads} threads; peak RSS {} MiB",
                r.views,
                r.seconds,
                peak_rss_mib().unwrap_or(0)
            )?;
            writeln!(out, "ingest: {:.1} views per s", r.views_per_s())?;
        }
        BenchWhat::Render { frames, scene } => {
            let t = grasp_sim::bench::bench_render(*frames, bench_scene(scene)?);
            throughput_lines(&mut out, "frames", &t)?;
            writeln!(out, "render: {:.1} frames per s", t.one_core_per_s)?;
        }
        BenchWhat::Scene { scenes, scene } => {
            let t = grasp_sim::bench::bench_scene(*scenes, bench_scene(scene)?);
            throughput_lines(&mut out, "scenes", &t)?;
            writeln!(out, "scene: {:.2} scenes per s", t.one_core_per_s)?;
        }
        BenchWhat::Trials {
            scenes,
            trials_per_scene,
            exact,
            scene,
            gripper,
        } => {
            let protocol = grasp_trials::trial::Protocol::default();
            let protocol = if *exact { protocol.exact() } else { protocol };
            let setup = trials_setup(scene, gripper)?;
            let b = grasp_trials::bench::bench_trials_with(
                &setup,
                *scenes,
                *trials_per_scene,
                &protocol,
            )?;
            writeln!(out, "scene: {}", setup.name)?;
            writeln!(
                out,
                "{} trials ({scenes} scenes × {trials_per_scene}); success rate {:.3}; {:.1} steps per trial, {:.1} simulated; {:.0} physics steps per s",
                b.trials,
                b.success_rate,
                b.steps_per_trial,
                b.simulated_steps_per_trial,
                b.steps_per_s
            )?;
            let cpu = b
                .one_core_per_cpu_s
                .map_or_else(String::new, |v| format!(", {v:.2} per CPU-second"));
            writeln!(out, "one core: {:.2} trials per s{cpu}", b.one_core_per_s)?;
            writeln!(
                out,
                "all cores ({} threads): {:.2} trials per s",
                b.threads, b.all_cores_per_s
            )?;
            writeln!(out, "trials: {:.2} per s", b.one_core_per_s)?;
        }
        BenchWhat::Shortcuts {
            scenes,
            trials_per_scene,
            scene,
            gripper,
        } => {
            let setup = trials_setup(scene, gripper)?;
            let rows = grasp_trials::bench::bench_shortcuts(
                &setup,
                *scenes,
                *trials_per_scene,
                &grasp_trials::trial::Protocol::default(),
            )?;
            writeln!(out, "scene: {}", setup.name)?;
            writeln!(
                out,
                "{:<22} {:>7} {:>9} {:>10} {:>11} {:>11} {:>9} {:>10}",
                "protocol",
                "trials",
                "agree %",
                "successes",
                "→ success",
                "→ failure",
                "trials/s",
                "steps/trial"
            )?;
            for r in &rows {
                writeln!(
                    out,
                    "{:<22} {:>7} {:>9.2} {:>10} {:>11} {:>11} {:>9.1} {:>10.1}",
                    r.protocol,
                    r.trials,
                    r.agree_percent(),
                    r.successes,
                    r.to_success,
                    r.to_failure,
                    r.trials_per_s,
                    r.simulated_steps_per_trial
                )?;
            }
            let all = rows.last().expect("eight protocols");
            writeln!(
                out,
                "shortcuts: {:.2} percent agreement",
                all.agree_percent()
            )?;
        }
        BenchWhat::Models {
            scenes,
            trials_per_scene,
        } => {
            use grasp_trials::bench::{BenchGripper, BenchSetup};
            let data = crate::sample_data_dir();
            let pads = BenchSetup::realistic(&data, BenchGripper::RobotiqPads)?;
            let art = BenchSetup::realistic(&data, BenchGripper::RobotiqArticulated)?;
            let mb = BenchSetup::realistic(&data, BenchGripper::RobotiqMultibody)?;
            let rows = grasp_trials::bench::bench_models(
                &pads,
                &[
                    ("pads", pads.gripper.clone()),
                    ("articulated", art.gripper.clone()),
                    ("multibody", mb.gripper.clone()),
                ],
                *scenes,
                *trials_per_scene,
                &grasp_trials::trial::Protocol::default(),
            )?;
            writeln!(
                out,
                "scene: realistic (DEM, 6 rocks, tube + banana), the 2F-85"
            )?;
            writeln!(
                out,
                "{:<34} {:>7} {:>16} {:>16} {:>10} {:>9} {:>11}",
                "gripper, protocol",
                "trials",
                "agree pads %",
                "agree own exact %",
                "successes",
                "trials/s",
                "steps/trial"
            )?;
            for r in &rows {
                writeln!(
                    out,
                    "{:<34} {:>7} {:>16.2} {:>16.2} {:>10} {:>9.1} {:>11.1}",
                    r.name,
                    r.trials,
                    r.agree_percent(),
                    r.agree_own_exact_percent(),
                    r.successes,
                    r.trials_per_s,
                    r.simulated_steps_per_trial
                )?;
            }
            let art_exact = rows
                .iter()
                .find(|r| r.name == "articulated, exact")
                .expect("an articulated exact row");
            writeln!(
                out,
                "models: {:.2} percent agreement",
                art_exact.agree_percent()
            )?;
        }
        BenchWhat::Train {
            arch,
            batch,
            size,
            steps,
        } => {
            let arch = match arch.as_str() {
                "resnet18" => grasp_train::Arch::Resnet18,
                "resnet34" => grasp_train::Arch::Resnet34,
                "resnet50" => grasp_train::Arch::Resnet50,
                other => anyhow::bail!("unknown arch `{other}` (resnet18, resnet34, resnet50)"),
            };
            let infer1 = grasp_train::bench::bench_infer(arch, 1, *size, 2, 10)?;
            writeln!(
                out,
                "inference batch 1: {:.1} ms latency ({infer1})",
                infer1.median_s * 1e3
            )?;
            let infer = grasp_train::bench::bench_infer(arch, *batch, *size, 1, 3)?;
            writeln!(out, "inference batch {batch}: {infer}")?;
            let train = grasp_train::bench::bench_train(arch, *batch, *size, 1, *steps)?;
            if let Some([fwd, bwd, upd]) = train.phases_s {
                writeln!(
                    out,
                    "training step: forward {fwd:.2} s, backward {bwd:.2} s, update {upd:.2} s"
                )?;
            }
            writeln!(out, "training: {train}")?;
            writeln!(out, "inference: {:.2} images per s", infer.images_per_s)?;
            writeln!(out, "train: {:.2} images per s", train.images_per_s)?;
        }
        BenchWhat::Sql { rows } => {
            let b = grasp_eval::bench_heatmap(*rows)?;
            writeln!(
                out,
                "heatmap over {} rows ({} images, {} partitions): runs {:?} s",
                b.rows, b.images, b.partitions, b.runs_s
            )?;
            writeln!(out, "sql: {:.3} s", b.median_s)?;
        }
    }
    Ok(())
}
