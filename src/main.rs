//! The `semloc` binary: parse arguments, run the subcommand, map errors to an exit code.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = semloc::cli::Cli::parse();
    match semloc::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
