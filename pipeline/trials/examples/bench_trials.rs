//! Prints the trial throughput figures; the last line is `trials: <value> per s` (one core,
//! per CPU-second when the platform reports it).
//!
//! `cargo run --release -p grasp-trials --example bench_trials -- [scenes] [trials_per_scene]
//! [--exact]` (`--exact`: every step simulated, no free-air fast-forward, no skipped lift or hold)

fn main() {
    let exact = std::env::args().any(|a| a == "--exact");
    let protocol = if exact {
        grasp_trials::trial::Protocol::default().exact()
    } else {
        grasp_trials::trial::Protocol::default()
    };
    let mut args = std::env::args().skip(1).filter(|a| a != "--exact");
    let scenes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let per: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let b = match grasp_trials::bench::bench_trials_with(
        &grasp_trials::bench::BenchSetup::reference(),
        scenes,
        per,
        &protocol,
    ) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    println!("trials timed: {} ({scenes} scenes × {per})", b.trials);
    println!("success rate: {:.3}", b.success_rate);
    println!("steps per trial: {:.1}", b.steps_per_trial);
    println!(
        "simulated steps per trial: {:.1}",
        b.simulated_steps_per_trial
    );
    println!("physics steps per s (one core): {:.0}", b.steps_per_s);
    println!("one core: {:.2} trials/s wall", b.one_core_per_s);
    if let Some(c) = b.one_core_per_cpu_s {
        println!("one core: {c:.2} trials per CPU-second");
    }
    println!(
        "all cores ({} threads): {:.2} trials/s",
        b.threads, b.all_cores_per_s
    );
    println!(
        "trials: {:.2} per s",
        b.one_core_per_cpu_s.unwrap_or(b.one_core_per_s)
    );
}
