//! Two processes on one correspondence cache (issue 15.3): each entry is
//! computed by one of them only, the other waits for its lock and reads what
//! it wrote; a lock whose holder was killed blocks nobody.
//!
//! The processes are this test binary run again as children, in the mode of
//! the `worker` test (ignored; it does nothing without its environment
//! variables), with a fake matcher that sleeps and tags what it returns with
//! its process, so the parent can tell who computed each entry.

use indicatif::ProgressBar;
use mvassoc_correspondence::{Correspondence, Grayscale, MatchError, Mask, Matcher, MatcherImage};
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::ImageSize;
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::{match_all, MatchingOptions};
use mvassoc_pipeline::pair::PairGeometry;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

const SIZE: ImageSize = ImageSize { width: 320, height: 180 };
const FRAMES: usize = 4;
const PAIRS: [(usize, usize); 2] = [(0, 3), (3, 6)];
const ENTRIES: usize = FRAMES * PAIRS.len();

/// One correspondence per call, tagged with its process (`confidence`), from
/// a pixel of each image (so every entry differs); each call sleeps first.
struct Tagged {
    tag: f32,
    sleep: Duration,
    calls: AtomicUsize,
}

impl Matcher for Tagged {
    fn name(&self) -> &str {
        "tagged"
    }
    fn fingerprint(&self) -> String {
        // The same for every process: they share the entries.
        "tagged-v1".into()
    }
    fn grayscale(&self) -> Grayscale {
        Grayscale::Luma8
    }
    fn match_pair(&self, a: &MatcherImage, b: &MatcherImage, _m: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(self.sleep);
        let (pa, pb) = (a.get(100, 90) * 255.0, b.get(200, 60) * 255.0);
        Ok(vec![Correspondence { pa: [pa, 1.0], pb: [pb, 2.0], confidence: self.tag }])
    }
}

fn render(root: &Path) {
    let mut cfg = mvassoc_synth::SynthConfig::new(root.to_path_buf(), FRAMES);
    cfg.size = SIZE;
    cfg.people = 5;
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
}

/// Matches every pair on every frame with `matcher` on the cache `cache`.
fn run(ds_root: &Path, cache: &Path, matcher: &Tagged) -> (Vec<Vec<Vec<Correspondence>>>, mvassoc_pipeline::matching::MatchStats) {
    let ds = Dataset::open(ds_root, None).unwrap();
    assert_eq!(ds.frames.len(), FRAMES);
    let pairs: Vec<PairGeometry> =
        PAIRS.iter().map(|&(a, b)| PairGeometry::new(&ds, CameraIndex(a), CameraIndex(b), SIZE, 100.0).unwrap()).collect();
    let opts = MatchingOptions { size: SIZE, cache: Some(CorrespondenceCache::new(cache)), remote: None };
    match_all(&ds, &pairs, &ds.frames, None, matcher, &opts, &ProgressBar::hidden()).unwrap()
}

/// The child's side. `MVASSOC_TEST_WORKER` = `TAG,SLEEP_MS,DATASET,CACHE`; with
/// `MVASSOC_TEST_BARRIER` = a folder, it waits there until every worker is ready.
#[test]
#[ignore = "a child process of the tests in this file; does nothing by itself"]
fn worker() {
    let Ok(spec) = std::env::var("MVASSOC_TEST_WORKER") else { return };
    let parts: Vec<&str> = spec.splitn(4, ',').collect();
    let matcher = Tagged {
        tag: parts[0].parse().unwrap(),
        sleep: Duration::from_millis(parts[1].parse().unwrap()),
        calls: AtomicUsize::new(0),
    };
    if let Ok(barrier) = std::env::var("MVASSOC_TEST_BARRIER") {
        // Start together, so that both really run at once.
        let barrier = PathBuf::from(barrier);
        std::fs::write(barrier.join(format!("ready-{}", parts[0])), b"").unwrap();
        let t0 = Instant::now();
        while std::fs::read_dir(&barrier).unwrap().count() < 2 {
            assert!(t0.elapsed() < Duration::from_secs(30), "the other worker never started");
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let (corrs, stats) = run(Path::new(parts[2]), Path::new(parts[3]), &matcher);
    // Who computed each entry, in [pair][frame] order, and the values.
    let values: Vec<String> =
        corrs.iter().flatten().map(|c| format!("{}:{}:{}", c[0].confidence, c[0].pa[0], c[0].pb[0])).collect();
    println!(
        "WORKER computed={} reused={} invalid={} calls={} values={}",
        stats.computed,
        stats.reused,
        stats.invalid,
        matcher.calls.load(Ordering::SeqCst),
        values.join(",")
    );
}

fn spawn_worker(spec: String, barrier: Option<&Path>) -> Child {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["worker", "--exact", "--ignored", "--nocapture", "--test-threads=1"])
        .env("MVASSOC_TEST_WORKER", spec)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if let Some(b) = barrier {
        cmd.env("MVASSOC_TEST_BARRIER", b);
    }
    cmd.spawn().unwrap()
}

#[derive(Debug)]
struct Report {
    computed: usize,
    reused: usize,
    invalid: usize,
    calls: usize,
    values: Vec<String>,
}

fn report(child: Child) -> Report {
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "worker failed: {}", String::from_utf8_lossy(&out.stdout));
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find_map(|l| l.split_once("WORKER ").map(|(_, r)| r)).unwrap_or_else(|| panic!("no report in: {text}"));
    let field = |name: &str| -> &str {
        line.split(' ').find_map(|kv| kv.strip_prefix(name).and_then(|r| r.strip_prefix('='))).unwrap()
    };
    let num = |name: &str| field(name).parse::<usize>().unwrap();
    Report {
        computed: num("computed"),
        reused: num("reused"),
        invalid: num("invalid"),
        calls: num("calls"),
        values: field("values").split(',').map(String::from).collect(),
    }
}

#[test]
fn two_processes_compute_each_entry_once() {
    let tmp = tempfile::tempdir().unwrap();
    let (ds, cache, barrier) = (tmp.path().join("ds"), tmp.path().join("cache"), tmp.path().join("barrier"));
    render(&ds);
    std::fs::create_dir(&barrier).unwrap();
    let spec = |tag: &str| format!("{tag},40,{},{}", ds.display(), cache.display());
    let (one, two) = (spawn_worker(spec("1"), Some(&barrier)), spawn_worker(spec("2"), Some(&barrier)));
    let (one, two) = (report(one), report(two));

    // Every entry was computed exactly once, by one of the two.
    assert_eq!(one.computed + two.computed, ENTRIES, "{one:?} {two:?}");
    for r in [&one, &two] {
        assert_eq!(r.computed + r.reused, ENTRIES, "{r:?}");
        assert_eq!(r.calls, r.computed, "{r:?}");
        assert_eq!(r.invalid, 0, "a torn or foreign entry was read: {r:?}");
    }
    // Both hold the same values, each entry the one its computer wrote: as
    // many entries carry a process's tag as that process computed.
    assert_eq!(one.values, two.values);
    assert_eq!(one.values.len(), ENTRIES);
    let tagged = |t: &str| one.values.iter().filter(|v| v.starts_with(&format!("{t}:"))).count();
    assert_eq!((tagged("1"), tagged("2")), (one.computed, two.computed), "{:?}", one.values);

    // The values are the matcher's (a process of its own, uncached, agrees), and
    // no lock file is left behind by the entries that were written.
    let alone = Tagged { tag: 0.0, sleep: Duration::ZERO, calls: AtomicUsize::new(0) };
    let (reference, _) = run(&ds, &tmp.path().join("cache-alone"), &alone);
    let strip = |v: &String| v.split_once(':').unwrap().1.to_string();
    let expected: Vec<String> =
        reference.iter().flatten().map(|c| format!("{}:{}", c[0].pa[0], c[0].pb[0])).collect();
    assert_eq!(one.values.iter().map(strip).collect::<Vec<_>>(), expected);
    let files = walk(&cache);
    assert_eq!(files.iter().filter(|p| p.extension().is_some_and(|e| e == "mvc")).count(), ENTRIES, "{files:?}");
    assert!(files.iter().all(|p| p.extension().is_some_and(|e| e == "mvc")), "{files:?}");
}

#[test]
fn a_lock_whose_holder_was_killed_blocks_nobody() {
    let tmp = tempfile::tempdir().unwrap();
    let (ds, cache) = (tmp.path().join("ds"), tmp.path().join("cache"));
    render(&ds);
    // A worker whose matcher never returns: it holds the lock of the entries
    // it started (one per thread) until it is killed.
    let mut child = KillOnDrop(spawn_worker(format!("1,3600000,{},{}", ds.display(), cache.display()), None));
    let child = &mut child.0;
    let t0 = Instant::now();
    let held = loop {
        let locks: Vec<PathBuf> = walk(&cache).into_iter().filter(|p| p.extension().is_some_and(|e| e == "lock")).collect();
        let held: Vec<PathBuf> = locks.into_iter().filter(|p| is_locked(p)).collect();
        if !held.is_empty() {
            break held;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the worker never took a lock");
        assert!(child.try_wait().unwrap().is_none(), "the worker ended");
        std::thread::sleep(Duration::from_millis(5));
    };
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // Its lock files are still there, and free.
    for p in &held {
        assert!(p.is_file() && !is_locked(p), "{}", p.display());
    }
    let matcher = Tagged { tag: 2.0, sleep: Duration::ZERO, calls: AtomicUsize::new(0) };
    let done = std::sync::mpsc::channel();
    let (ds2, cache2) = (ds.clone(), cache.clone());
    std::thread::spawn(move || {
        let (_, stats) = run(&ds2, &cache2, &matcher);
        done.0.send(stats).unwrap();
    });
    let stats = done.1.recv_timeout(Duration::from_secs(30)).expect("blocked on a dead process's lock");
    assert_eq!((stats.computed, stats.reused, stats.invalid), (ENTRIES, 0, 0));
}

/// Kills the child (SIGKILL) when the test ends, failed or not.
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Whether another open file description holds an exclusive lock on `p`.
fn is_locked(p: &Path) -> bool {
    let f = std::fs::OpenOptions::new().write(true).open(p).unwrap();
    match fs4::FileExt::try_lock(&f) {
        Ok(()) => false,
        Err(fs4::TryLockError::WouldBlock) => true,
        Err(e) => panic!("{}: {e}", p.display()),
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else { return out };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
