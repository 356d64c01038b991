//! Stand-alone `mvassoc-synth` (the same as `mvassoc synth`), for tests and
//! memory measurements without the rest of the CLI.

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "mvassoc-synth", version, about = "Render a synthetic WILDTRACK-layout dataset")]
struct Cli {
    #[command(flatten)]
    args: mvassoc_synth::cli::SynthArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match mvassoc_synth::cli::run(&cli.args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
