"""Wall and CPU time per iteration for the tools/*_bench.py scripts, printed like
the Rust benches without criterion (crates/matchers/benches/timing/mod.rs) so the
two sides read alike. Imported by the scripts beside it (run from any folder)."""

import time

import numpy as np


def timeit(label, fn, iters):
    """Runs `fn` once to warm up, then `iters` times; prints the median and minimum
    wall time and the CPU time per iteration, and what the warm-up returned when it is a
    count (other results, tensors say, are not printed)."""
    out = fn()  # warm-up
    ts = []
    c0 = time.process_time()
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    cpu = (time.process_time() - c0) / iters
    ts = np.array(ts)
    extra = f" ({out} outputs)" if isinstance(out, (int, np.integer)) else ""
    print(f"{label}: median {np.median(ts)*1e3:.1f} ms, min {ts.min()*1e3:.1f} ms, cpu {cpu*1e3:.1f} ms/iter over {iters}{extra}")
