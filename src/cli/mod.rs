//! Command-line interface: argument definitions and one module per subcommand.

pub mod calibrate;
pub mod eval;
pub mod inspect;
pub mod likelihood;
pub mod replay;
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
    /// List an MCAP file's channels, message counts, rates and the role semloc gives each.
    Inspect(inspect::Args),
    /// Simulate a named scenario (hallway, fig4, fig5, fig9, office) and write it as an MCAP recording.
    Simulate(simulate::Args),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        // Not locked for the whole run: with --stdout, Rerun's writer thread needs standard output.
        Command::Replay(args) => replay::run(&args, &mut std::io::stdout()),
        Command::Eval(args) => eval::run(&args, &mut std::io::stdout().lock()),
        Command::Likelihood(args) => likelihood::run(&args, &mut std::io::stdout().lock()),
        Command::Calibrate(args) => calibrate::run(&args, &mut std::io::stdout().lock()),
        Command::Inspect(args) => inspect::run(&args, &mut std::io::stdout().lock()),
        Command::Simulate(args) => simulate::run(&args, &mut std::io::stdout().lock()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_likelihood_arguments() {
        let cli = Cli::try_parse_from([
            "semloc", "likelihood", "--map", "m.json", "--pose", "1,2,30", "--detection", "door:0.8:10", "--detection",
            "chair:0.5:-20", "--clutter-rate", "1.5",
        ])
        .unwrap();
        let Command::Likelihood(a) = cli.command else { panic!("expected likelihood") };
        assert_eq!(a.pose, "1,2,30");
        assert_eq!(a.detection.len(), 2);
        assert_eq!(a.clutter_rate, Some(1.5));
        assert!(Cli::try_parse_from(["semloc", "likelihood", "--pose", "1,2,3"]).is_err(), "--map is required");
        assert!(Cli::try_parse_from(["semloc", "likelihood", "--map", "m", "--pose", "0,0,0", "--method", "magic"]).is_err());
    }
}
