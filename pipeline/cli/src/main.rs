//! `grasp`: a data-pipeline engine that teaches planetary rovers to grasp unseen objects.

mod commands;
mod env_vars;
mod kinds;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// grasp: simulate planetary grasp scenes, ingest public grasp datasets, train and evaluate grasp
/// detectors, all as declarative pipelines over Parquet tables of one grasp schema.
#[derive(Debug, Parser)]
#[command(
    name = "grasp",
    version,
    propagate_version = true,
    max_term_width = 100
)]
struct Cli {
    /// Quieter: no progress bars, warnings and errors only in the log.
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a pipeline: every stale stage, in dependency order, skipping fresh ones.
    Run(commands::run::RunArgs),
    /// Show each stage of a pipeline as fresh, stale (and why) or missing.
    Status(commands::run::StatusArgs),
    /// List the stage kinds a pipeline can use.
    Kinds,
    /// Print the Arrow schemas of the tables (or write/check the committed `schemas/` folder).
    Schema(commands::schema::SchemaArgs),
    /// Run a read-only SQL query over the tables of a workspace (DataFusion).
    Sql(commands::sql::SqlArgs),
    /// Row count, schema and a few rows of a table.
    Inspect(commands::inspect::InspectArgs),
    /// Predict the top-1 grasp rectangle of one image with a trained checkpoint.
    Predict(commands::predict::PredictArgs),
    /// Benchmarks; each prints its headline figure last, as `<name>: <value> <unit>`.
    Bench(commands::bench::BenchArgs),
}

fn init_logging(quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let default = if quiet { "warn" } else { "info" };
    let filter =
        EnvFilter::try_from_env(env_vars::GRASP_LOG).unwrap_or_else(|_| EnvFilter::new(default));
    let ansi = std::io::stderr().is_terminal() && std::env::var_os(env_vars::NO_COLOR).is_none();
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .with_target(false)
        .init();
}

/// mimalloc, told never to hand freed memory back to the kernel. A training step frees and
/// reallocates gigabytes of activations; glibc's malloc maps every block over 32 MiB fresh
/// from the kernel and unmaps it on free, and mimalloc's default purges after a second, so a
/// third of a ResNet-50 step went to page faults and clearing new pages (ResNet-50, batch 32,
/// 224 px, 2 cores: 1.48 images/s with glibc, 1.60 with mimalloc's defaults, 2.15 without
/// purging). The cost: the process keeps its peak size until it exits (8.6 GiB against
/// 7.5 GiB for that benchmark), which a batch command can afford.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` in mimalloc v3's `mi_option_e` (`mimalloc.h`); -1 = never purge.
const MI_OPTION_PURGE_DELAY: i32 = 15;

fn keep_freed_memory() {
    #[allow(unsafe_code)]
    // SAFETY: `mi_option_set` only stores a global option value; any thread may call it at any
    // time, and the option's index is the one of the mimalloc version libmimalloc-sys builds.
    unsafe {
        libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    init_logging(cli.quiet);
    let quiet = cli.quiet || !std::io::stderr().is_terminal();
    let result = match cli.command {
        Command::Run(args) => commands::run::run(&args, quiet),
        Command::Status(args) => commands::run::status(&args),
        Command::Kinds => commands::run::kinds(),
        Command::Schema(args) => commands::schema::schema(&args),
        Command::Sql(args) => commands::sql::sql(&args),
        Command::Inspect(args) => commands::inspect::inspect(&args),
        Command::Predict(args) => commands::predict::predict(&args),
        Command::Bench(args) => commands::bench::bench(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A closed pipe (`grasp sql … | head`) is not an error.
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// The repository's sample-data folder: `$GRASP_SAMPLE_DATA`, else `../shared/data` beside the
/// current folder.
pub(crate) fn sample_data_dir() -> PathBuf {
    std::env::var_os(env_vars::GRASP_SAMPLE_DATA)
        .map_or_else(|| PathBuf::from("../shared/data"), PathBuf::from)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_purge_delay_option_is_the_one_set() {
        #[allow(unsafe_code)]
        // SAFETY: reads one of mimalloc's global options.
        let get = || unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        // mimalloc v3's default purge delay is 1000 ms (`options.c`): the index names it.
        assert_eq!(get(), 1000);
        super::keep_freed_memory();
        assert_eq!(get(), -1);
    }
}
