//! `cbrc`: the command line of the cbrc crane control stack.
//!
//! Errors leave through one place ([`main`]): bad input (arguments, configuration,
//! infeasible geometry) exits with code 2 and one line on stderr; failures of the
//! machine (I/O) exit with code 1. `--json` output is one JSON object on stdout and
//! nothing else on stdout.

mod design;
mod plot;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// cbrc: control stack for cable-based robotic cranes with variable-radius drums.
#[derive(Debug, Parser)]
#[command(name = "cbrc", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Design a crane from the paper's analyses: kinematics, tensions, VRD profile, errors.
    #[command(subcommand)]
    Design(design::DesignCommand),
}

/// An error caused by the machine rather than by the input (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SystemError(pub String);

fn exit_code_of(err: &anyhow::Error) -> u8 {
    let system = err.chain().any(|e| e.is::<std::io::Error>() || e.is::<SystemError>());
    if system {
        1
    } else {
        2
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion) => {
            e.exit()
        }
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
        Err(e) => {
            // One line: clap's first line names the argument and the value; the rest is a hint.
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().map(str::trim).take_while(|l| !l.is_empty()).collect();
            eprintln!("{} (see --help)", first.join(" "));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Design(cmd) => design::run(cmd),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let msg = err.chain().map(|e| e.to_string()).collect::<Vec<_>>().join(": ");
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(exit_code_of(&err))
        }
    }
}
