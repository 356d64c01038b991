//! `mvassoc synth`: writes the embedded default dataset, a synthetic scene in
//! the WILDTRACK layout. Arguments and the command live in `mvassoc-synth`
//! (so its tests can run the command); this module hands them to the CLI.

pub use mvassoc_synth::cli::SynthArgs;

/// Runs `mvassoc synth`.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    mvassoc_synth::cli::run(args)
}
