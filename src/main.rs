//! The `semloc` binary: parse arguments, run the subcommand, map errors to an exit code.

use clap::Parser;

mod cli;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    // SEMLOC_KERNEL, if set, must name a kernel this CPU runs.
    if let Err(e) = semloc::permanent::Kernel::from_env() {
        eprintln!("Error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    // The subcommand runs on a worker of the pool it parallelises over, so a
    // parallel pass (a filter step makes several) is split between the
    // workers instead of waking one and putting this thread to sleep.
    // The main thread's usual stack (8 MiB), not a worker's default 2 MiB.
    let pool = match rayon::ThreadPoolBuilder::new().stack_size(8 << 20).build() {
        Ok(pool) => pool,
        Err(e) => {
            eprintln!("Error: could not start the worker threads: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match pool.install(|| cli::run(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // The reader went away (`semloc inspect f.mcap | head`): not an error.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("Error: {}", cli::error_text(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
