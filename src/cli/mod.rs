//! Command-line interface: argument definitions and one module per subcommand.

pub mod batch;
pub mod calibrate;
pub mod eval;
pub mod inspect;
pub mod likelihood;
pub mod map;
pub mod paired;
pub mod replay;
pub mod settings;
pub mod simulate;
pub mod topics;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};

use semloc::choice::Choice;

/// The value parser of a named choice (`semloc::choice`): its names are the
/// possible values clap lists and checks.
pub fn choice<T: Choice + Send + Sync>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::ALL.iter().map(|c| c.name())).try_map(|s| semloc::choice::parse::<T>(&s))
}

/// Semantic localization via the matrix permanent (Atanasov et al., RSS 2014).
#[derive(Debug, Parser)]
#[command(name = "semloc", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay a recording through the filter and write what it did to a Rerun .rrd (the main job).
    Replay(Box<replay::Args>),
    /// Reproduce Table I, Fig. 6 and a scaling study on fresh simulations (`eval merge` combines shards).
    Eval(Box<eval::Args>),
    /// Evaluate the set likelihood (eq. 8) of detections at one pose, by every method, with association marginals.
    Likelihood(likelihood::Args),
    /// Learn the observation model (detection, bearing, confusion, scores, clutter) from a recording with ground truth, by EM.
    Calibrate(Box<calibrate::Args>),
    /// Build the semantic map from a recording with ground truth (EM over the association marginals of eq. 8); with --prior-map, report what was added, moved and is missing.
    Map(Box<map::Args>),
    /// List an MCAP file's channels, message counts, rates and the role semloc gives each.
    Inspect(inspect::Args),
    /// Replay many recordings (a manifest or a folder) with one set of settings: a report, and a regression gate against a baseline (`batch merge` combines shards).
    Batch(Box<batch::Args>),
    /// Simulate a named scenario (hallway, fig4, fig5, fig9, office) and write it as an MCAP recording.
    Simulate(simulate::Args),
}

/// This process's command line, as `semloc ...` (recorded beside results).
pub fn command_line() -> String {
    std::iter::once("semloc".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ")
}

/// Writes `text` to `path`, naming the file when it cannot.
pub fn write_text(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

/// An error and its causes on one line, each cause once (an error that
/// already quotes its source is not followed by it again).
pub fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !text.contains(&c) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&c);
        }
    }
    text
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        // Not locked for the whole run: with --stdout, Rerun's writer thread needs standard output.
        Command::Replay(args) => replay::run(&args, &mut std::io::stdout()),
        Command::Eval(args) => eval::run(&args, &mut std::io::stdout().lock()),
        Command::Likelihood(args) => likelihood::run(&args, &mut std::io::stdout().lock()),
        Command::Calibrate(args) => calibrate::run(&args, &mut std::io::stdout().lock()),
        Command::Map(args) => map::run(&args, &mut std::io::stdout().lock()),
        Command::Inspect(args) => inspect::run(&args, &mut std::io::stdout().lock()),
        Command::Batch(args) => batch::run(&args, &mut std::io::stdout().lock()),
        Command::Simulate(args) => simulate::run(&args, &mut std::io::stdout().lock()),
    }
}
