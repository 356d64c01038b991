//! `mvassoc synth`: writes the embedded default dataset, a synthetic scene in
//! the WILDTRACK layout. Arguments and the command live in `mvassoc-synth`
//! (so its tests can run the command); this module hands them to the CLI.
//!
//! Wiring (main.rs): `mod cmd_synth;`, a variant
//! `Synth(cmd_synth::SynthArgs)` documented "Render a synthetic
//! WILDTRACK-layout dataset", and `Command::Synth(a) => cmd_synth::run(a)`;
//! crates/cli/Cargo.toml needs `mvassoc-synth.workspace = true`.

pub use mvassoc_synth::cli::SynthArgs;

/// Runs `mvassoc synth`.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    mvassoc_synth::cli::run(args)
}
