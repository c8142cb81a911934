//! The study on cheap synthetic objectives (no training): TPE against random search, the
//! pruners, failures, resume and parallel determinism.

use std::sync::atomic::{AtomicUsize, Ordering};

use grasp_search::study::{Journal, Objective, Reporter, StudyConfig, Trial, Verdict, run_study};
use grasp_search::{
    Direction, Distribution, PrunerConfig, Reduce, SamplerConfig, TrialRecord, TrialState,
    optimization_history, param_importance, slices,
};
use serde_json::Value;

/// The Branin function on x ∈ [−5, 10], y ∈ [0, 15]: minimum 0.397887 at three points.
fn branin(x: f64, y: f64) -> f64 {
    use std::f64::consts::PI;
    let b = 5.1 / (4.0 * PI * PI);
    let c = 5.0 / PI;
    let t = 1.0 / (8.0 * PI);
    (y - b * x * x + c * x - 6.0).powi(2) + 10.0 * (1.0 - t) * x.cos() + 10.0
}

fn num(t: &Trial<'_>, name: &str) -> f64 {
    t.params[name].as_f64().unwrap()
}

/// Test-only objective hook: Branin as a one-epoch trial.
struct Branin;

impl Objective for Branin {
    fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
        r.report(branin(num(t, "x"), num(t, "y")));
        Ok(())
    }
}

fn branin_space() -> grasp_search::Space {
    grasp_search::stage::space_of(&[
        (
            "x",
            Distribution::Uniform {
                low: -5.0,
                high: 10.0,
                step: None,
            },
        ),
        (
            "y",
            Distribution::Uniform {
                low: 0.0,
                high: 15.0,
                step: None,
            },
        ),
    ])
}

fn config(space: grasp_search::Space, sampler: SamplerConfig, n: usize, seed: u64) -> StudyConfig {
    StudyConfig {
        name: "test".into(),
        space,
        sampler,
        pruner: PrunerConfig::None,
        direction: Direction::Minimize,
        reduce: Reduce::Best,
        n_trials: n,
        parallel: 1,
        seed,
    }
}

fn tpe() -> SamplerConfig {
    SamplerConfig::Tpe {
        n_startup_trials: 10,
        n_ei_candidates: 24,
        prior_weight: 1.0,
        gamma: 0.1,
    }
}

fn quiet(_: String) {}

fn best(trials: &[TrialRecord]) -> f64 {
    trials
        .iter()
        .filter_map(|t| t.objective)
        .fold(f64::INFINITY, f64::min)
}

fn study(cfg: &StudyConfig, objective: &dyn Objective) -> Vec<TrialRecord> {
    let dir = tempfile::tempdir().unwrap();
    let journal = Journal::open(dir.path()).unwrap().with_sync(false);
    run_study(cfg, objective, &journal, &[], &quiet)
        .unwrap()
        .trials
}

/// One-sided sign test: P(X ≥ wins) for X ~ Binomial(n, ½).
fn sign_test_p(wins: usize, n: usize) -> f64 {
    let choose = |n: usize, k: usize| -> f64 {
        (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
    };
    (wins..=n).map(|k| choose(n, k)).sum::<f64>() / 2f64.powi(n as i32)
}

#[test]
fn tpe_beats_random_search_on_branin_across_seeds() {
    // A paired comparison over the fixed seeds 0..20, the same budget of 100 trials each. TPE's
    // first 10 trials are random draws from the same stream as random search's (common random
    // numbers), so a seed where neither improves on those is a tie. Measured when written:
    // TPE better on 17, tied on 1, worse on 2; mean best 0.495 against 0.840 (optimum
    // 0.397887).
    let (mut wins, mut ties, mut rows) = (0, 0, Vec::new());
    for seed in 0..20 {
        let r = best(&study(
            &config(branin_space(), SamplerConfig::Random, 100, seed),
            &Branin,
        ));
        let t = best(&study(&config(branin_space(), tpe(), 100, seed), &Branin));
        wins += usize::from(t < r);
        ties += usize::from(t == r);
        rows.push((seed, t, r));
    }
    let p = sign_test_p(wins, 20 - ties);
    let mean = |f: fn(&(u64, f64, f64)) -> f64| rows.iter().map(f).sum::<f64>() / 20.0;
    let (mean_tpe, mean_random) = (mean(|r| r.1), mean(|r| r.2));
    eprintln!(
        "TPE better on {wins}/20 seeds ({ties} ties), sign test p = {p:.2e}; mean best {mean_tpe:.4} vs random {mean_random:.4}"
    );
    assert!(wins >= 16, "TPE won {wins}/20: {rows:?}");
    assert!(p < 0.01, "sign test p = {p}");
    assert!(mean_tpe < mean_random, "{mean_tpe} vs {mean_random}");
}

#[test]
fn tpe_handles_mixed_spaces_deterministically() {
    // A categorical, a log-uniform and an integer parameter; the best is kind b, lr 1e-3,
    // width 64.
    struct Mixed;
    impl Objective for Mixed {
        fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
            let kind = match t.params["kind"].as_str().unwrap() {
                "a" => 1.0,
                "b" => 0.0,
                _ => 2.0,
            };
            let lr = (num(t, "lr").log10() + 3.0).powi(2);
            let w = ((t.params["width"].as_i64().unwrap() as f64).log2() - 6.0).powi(2);
            r.report(kind + lr + 0.5 * w);
            Ok(())
        }
    }
    let space = grasp_search::stage::space_of(&[
        (
            "kind",
            Distribution::Categorical {
                choices: vec!["a".into(), "b".into(), "c".into()],
            },
        ),
        (
            "lr",
            Distribution::LogUniform {
                low: 1e-6,
                high: 1.0,
            },
        ),
        (
            "width",
            Distribution::Int {
                low: 4,
                high: 1024,
                step: 1,
                log: true,
            },
        ),
    ]);
    let cfg = config(space, tpe(), 40, 7);
    let a = study(&cfg, &Mixed);
    let b = study(&cfg, &Mixed);
    let strip = |v: &[TrialRecord]| -> Vec<(String, Option<f64>)> {
        v.iter()
            .map(|t| (t.params_json.clone(), t.objective))
            .collect()
    };
    assert_eq!(strip(&a), strip(&b), "same seed, same study");
    let tpe_trials = a.iter().filter(|t| t.sampler == "tpe").count();
    assert_eq!(tpe_trials, 30);
    // The TPE half lands on kind b far more often than a third of the time.
    let b_share = a[10..]
        .iter()
        .filter(|t| t.params_json.contains(r#""kind":"b""#))
        .count();
    assert!(b_share >= 15, "{b_share}/30 on the best kind");
    assert!(best(&a) < 0.5, "{}", best(&a));
    // Plot data over the mixed study.
    let imp = param_importance(&a);
    assert_eq!(imp.len(), 3);
    assert!((imp.iter().map(|i| i.importance).sum::<f64>() - 1.0).abs() < 1e-9);
    let hist = optimization_history(&a, Direction::Minimize);
    assert_eq!(hist.len(), 40);
    assert!(
        hist.windows(2)
            .all(|w| w[1].best_so_far.unwrap() <= w[0].best_so_far.unwrap())
    );
    assert_eq!(slices(&a).len(), 120);
}

/// Test-only objective with epochs: the value after epoch k is q·(k+1)/5 (maximise), where q
/// is the trial's `q` choice; trials that get a prune verdict stop.
struct Curves {
    epochs: usize,
}

impl Objective for Curves {
    fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
        let q = num(t, "q");
        for k in 0..self.epochs {
            if r.report(q * (k + 1) as f64 / self.epochs as f64) != Verdict::Continue {
                break;
            }
        }
        Ok(())
    }
}

fn q_space() -> grasp_search::Space {
    let qs = [0.9, 0.5, 0.55, 0.6, 0.52, 0.1, 0.58, 0.57];
    grasp_search::stage::space_of(&[(
        "q",
        Distribution::Categorical {
            choices: qs.iter().map(|&q| Value::from(q)).collect(),
        },
    )])
}

#[test]
fn median_pruner_prunes_a_clearly_bad_trial_and_never_the_best() {
    let mut bad_pruned = 0;
    for seed in 0..6 {
        let cfg = StudyConfig {
            direction: Direction::Maximize,
            pruner: PrunerConfig::Median {
                n_startup_trials: 2,
                n_warmup_epochs: 1,
                interval_epochs: 1,
            },
            ..config(q_space(), SamplerConfig::Grid { points: 8 }, 8, seed)
        };
        let trials = study(&cfg, &Curves { epochs: 5 });
        assert_eq!(trials.len(), 8);
        let q = |t: &TrialRecord| t.params[0].label.parse::<f64>().unwrap();
        let best = trials.iter().find(|t| q(t) == 0.9).unwrap();
        assert_eq!(best.state, TrialState::Complete, "seed {seed}: {best:?}");
        assert!((best.objective.unwrap() - 0.9).abs() < 1e-12);
        let bad = trials.iter().find(|t| q(t) == 0.1).unwrap();
        let completed_before = trials
            .iter()
            .filter(|t| t.trial_id < bad.trial_id && t.state == TrialState::Complete)
            .count();
        if completed_before >= 2 {
            // Pruned at the first epoch after the warm-up.
            assert_eq!(bad.state, TrialState::Pruned, "seed {seed}: {trials:#?}");
            assert_eq!(bad.intermediate.len(), 2);
            assert_eq!(bad.objective, None);
            bad_pruned += 1;
        }
        // Nothing better than the median of the completed trials is ever pruned.
        for t in trials.iter().filter(|t| t.state == TrialState::Pruned) {
            let before: Vec<f64> = trials
                .iter()
                .filter(|o| o.trial_id < t.trial_id && o.state == TrialState::Complete)
                .map(q)
                .collect();
            assert!(before.iter().filter(|&&b| b > q(t)).count() * 2 >= before.len());
        }
    }
    assert!(
        bad_pruned >= 4,
        "the bad trial was pruned in {bad_pruned}/6 studies"
    );
}

#[test]
fn successive_halving_stops_most_trials_early() {
    let cfg = StudyConfig {
        direction: Direction::Maximize,
        pruner: PrunerConfig::SuccessiveHalving {
            min_resource: 1,
            reduction_factor: 2,
            min_early_stopping_rate: 0,
        },
        ..config(q_space(), SamplerConfig::Grid { points: 8 }, 8, 3)
    };
    let trials = study(&cfg, &Curves { epochs: 4 });
    let pruned = trials
        .iter()
        .filter(|t| t.state == TrialState::Pruned)
        .count();
    assert!(pruned >= 3, "{trials:#?}");
    let best = trials.iter().find(|t| t.params[0].label == "0.9").unwrap();
    assert_eq!(best.state, TrialState::Complete);
}

#[test]
fn failed_trials_are_recorded_and_the_search_goes_on() {
    // NaN where x > 5, an error where y > 12: recorded as failed, the study still runs all.
    struct Flaky;
    impl Objective for Flaky {
        fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
            let (x, y) = (num(t, "x"), num(t, "y"));
            if y > 12.0 {
                return Err(format!("y = {y} is out of reach"));
            }
            r.report(if x > 5.0 { f64::NAN } else { branin(x, y) });
            Ok(())
        }
    }
    let trials = study(&config(branin_space(), tpe(), 30, 1), &Flaky);
    assert_eq!(trials.len(), 30);
    let failed: Vec<_> = trials
        .iter()
        .filter(|t| t.state == TrialState::Failed)
        .collect();
    assert!(!failed.is_empty());
    for t in &failed {
        let e = t.error.as_deref().unwrap();
        assert!(
            e.contains("non-finite objective value NaN at epoch 0") || e.contains("out of reach"),
            "{e}"
        );
        assert_eq!(t.objective, None);
    }
    let complete = trials
        .iter()
        .filter(|t| t.state == TrialState::Complete)
        .count();
    assert!(complete >= 10 && best(&trials).is_finite(), "{trials:#?}");
}

/// Branin, counting the trials it runs.
struct Counting<'a>(&'a AtomicUsize);

impl Objective for Counting<'_> {
    fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
        self.0.fetch_add(1, Ordering::SeqCst);
        Branin.run(t, r)
    }
}

#[test]
fn an_interrupted_study_resumes_at_the_right_trial_count() {
    let cfg = |n| config(branin_space(), tpe(), n, 11);
    let straight = study(&cfg(16), &Branin);

    let dir = tempfile::tempdir().unwrap();
    let journal = Journal::open(dir.path()).unwrap();
    // First run: 12 trials. Then "killed" during trial 11: its record is lost, its folder
    // half-written.
    let first = run_study(&cfg(12), &Branin, &journal, &[], &quiet).unwrap();
    assert_eq!((first.ran, first.trials.len()), (12, 12));
    std::fs::remove_file(dir.path().join("trial-00011.json")).unwrap();
    std::fs::create_dir_all(journal.trial_dir(11).join("checkpoints")).unwrap();

    let counted = AtomicUsize::new(0);
    let lines = std::sync::Mutex::new(Vec::new());
    let log = |m: String| lines.lock().unwrap().push(m);
    let resumed = run_study(&cfg(16), &Counting(&counted), &journal, &[], &log).unwrap();
    // Trial 11 again, then 12..16.
    assert_eq!(counted.load(Ordering::SeqCst), 5);
    assert_eq!(resumed.ran, 5);
    assert_eq!(resumed.trials.len(), 16);
    assert!(
        lines.lock().unwrap()[0].contains("11 trials recorded, 5 to run"),
        "{:?}",
        lines.lock().unwrap()
    );
    let key = |v: &[TrialRecord]| -> Vec<(u32, String, Option<f64>)> {
        v.iter()
            .map(|t| (t.trial_id, t.params_json.clone(), t.objective))
            .collect()
    };
    assert_eq!(
        key(&resumed.trials),
        key(&straight),
        "resumed = uninterrupted"
    );

    // Resuming from records alone (a committed trials table, no journal) gives the same.
    let dir2 = tempfile::tempdir().unwrap();
    let fresh = Journal::open(dir2.path()).unwrap();
    let again = run_study(&cfg(16), &Branin, &fresh, &first.trials[..11], &quiet).unwrap();
    assert_eq!(again.ran, 5);
    assert_eq!(key(&again.trials), key(&straight));
}

#[test]
fn parallel_trials_are_deterministic_per_seed() {
    let cfg = StudyConfig {
        parallel: 3,
        ..config(branin_space(), tpe(), 20, 5)
    };
    let a = study(&cfg, &Branin);
    let b = study(&cfg, &Branin);
    let key = |v: &[TrialRecord]| -> Vec<(u32, String)> {
        v.iter()
            .map(|t| (t.trial_id, t.params_json.clone()))
            .collect()
    };
    assert_eq!(a.len(), 20);
    assert_eq!(key(&a), key(&b));
}

/// Branin with an integer y.
struct Int;

impl Objective for Int {
    fn run(&self, t: &Trial<'_>, r: &mut Reporter<'_>) -> Result<(), String> {
        r.report(branin(num(t, "x"), t.params["y"].as_i64().unwrap() as f64));
        Ok(())
    }
}

#[test]
fn grid_visits_every_point_once_then_stops() {
    let space = grasp_search::stage::space_of(&[
        (
            "x",
            Distribution::Uniform {
                low: -5.0,
                high: 10.0,
                step: None,
            },
        ),
        (
            "y",
            Distribution::Int {
                low: 0,
                high: 15,
                step: 5,
                log: false,
            },
        ),
    ]);
    let trials = study(
        &config(space, SamplerConfig::Grid { points: 4 }, 100, 0),
        &Int,
    );
    assert_eq!(trials.len(), 16, "4 x values × 4 y values");
    let mut seen: Vec<&str> = trials.iter().map(|t| t.params_json.as_str()).collect();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), 16);
}
