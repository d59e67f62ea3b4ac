//! The `kpbev` command line: parses the arguments and runs the subcommand (`cli/`).

mod cli;

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match cli::run(cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        // `kpbev ... | head`: the reader has gone; nothing more to say.
        Err(e) if cli::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "kpbev: {e:#}");
            ExitCode::FAILURE
        }
    }
}
