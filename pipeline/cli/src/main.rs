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

fn main() -> ExitCode {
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
