//! Wall and CPU time per iteration, shared by the benches that time without
//! criterion (so their numbers read like tools/*_bench.py's, which time the
//! PyTorch references the same way), and their tracing switch.

// each bench includes this module and uses part of it
#![allow(dead_code)]

use std::time::Instant;

/// Process CPU time (all threads), seconds, from /proc/self/stat (Linux).
pub fn cpu_time() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

/// Runs `f` once to warm up, then `iters` times; prints the median and
/// minimum wall time and the CPU time per iteration (`f` returns how many
/// outputs it made, printed beside).
pub fn time(label: &str, iters: usize, mut f: impl FnMut() -> usize) {
    let n = f(); // warm-up
    let mut walls = vec![];
    let c0 = cpu_time();
    for _ in 0..iters {
        let t = Instant::now();
        f();
        walls.push(t.elapsed().as_secs_f64());
    }
    let cpu = (cpu_time() - c0) / iters as f64;
    walls.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{label}: median {:.1} ms, min {:.1} ms, cpu {:.1} ms/iter over {iters} ({n} outputs)",
        walls[iters / 2] * 1e3,
        walls[0] * 1e3,
        cpu * 1e3
    );
}

/// The matcher's stage spans on stderr, with their times, when `MVASSOC_TRACE` names a level
/// (`info`: the stages; `debug`: LightGlue's layers and their parts), as the CLI does.
pub fn trace_from_env() {
    let Some(level) = std::env::var("MVASSOC_TRACE").ok().and_then(|v| v.parse::<tracing_subscriber::filter::LevelFilter>().ok()) else {
        return;
    };
    tracing_subscriber::fmt()
        .with_max_level(level)
        .with_span_events(tracing_subscriber::fmt::format::FmtSpan::CLOSE)
        .with_writer(std::io::stderr)
        .init();
}
