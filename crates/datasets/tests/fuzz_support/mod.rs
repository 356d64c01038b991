//! The fuzz harness shared by the fuzz suites of issue 15 (included with
//! `#[path]` by `crates/pipeline/tests/fuzz_cache.rs` and
//! `crates/cli/tests/fuzz_cli.rs`): deterministic proptest runs, panic and
//! hang detection, and structure-aware mutations of seed files.
//!
//! Every target runs `MVASSOC_FUZZ_CASES` cases (its own CI-slice default
//! otherwise) from a fixed seed (`MVASSOC_FUZZ_SEED` changes it), so plain
//! `cargo test` always runs the same inputs. A case fails when the code under
//! test panics, when it takes more than [`CASE_LIMIT`], or when its oracle
//! rejects the outcome; proptest then shrinks it to a minimal input. A case
//! that never returns is caught by a watchdog thread, which prints the input
//! and aborts the test binary after [`HANG_ABORT`].

#![allow(dead_code)]

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed, TestCaseError, TestError, TestRng, TestRunner};
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A case that takes longer than this fails as a hang.
pub const CASE_LIMIT: Duration = Duration::from_secs(2);
/// A case still running after this aborts the process (it will never return).
pub const HANG_ABORT: Duration = Duration::from_secs(30);
/// The default seed of every target (`MVASSOC_FUZZ_SEED` overrides it).
pub const DEFAULT_SEED: u64 = 0x15_f022;

/// What one case gave: a valid value, or an error whose message passed the oracle.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The input was accepted (and the value passed the oracle's checks).
    Valid,
    /// The input was refused with this message (already checked).
    Refused(String),
}

/// The figures of one target's run.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub cases: u64,
    pub valid: u64,
    pub refused: u64,
    pub kinds: usize,
    pub slowest: Duration,
    pub elapsed: Duration,
}

/// Cases per target: `MVASSOC_FUZZ_CASES`, else the target's CI default.
pub fn cases(default: u32) -> u32 {
    match std::env::var("MVASSOC_FUZZ_CASES") {
        Ok(v) => v.trim().parse().unwrap_or_else(|_| panic!("MVASSOC_FUZZ_CASES={v} is not a count")),
        Err(_) => default,
    }
}

fn seed() -> u64 {
    match std::env::var("MVASSOC_FUZZ_SEED") {
        Ok(v) => v.trim().parse().unwrap_or_else(|_| panic!("MVASSOC_FUZZ_SEED={v} is not a u64")),
        Err(_) => DEFAULT_SEED,
    }
}

/// A 32-byte ChaCha seed from the run's seed and the target's name, so that
/// targets draw independent streams and adding one does not change another.
fn target_seed(name: &str) -> [u8; 32] {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed();
    let mut out = [0u8; 32];
    for (i, chunk) in out.chunks_mut(8).enumerate() {
        for b in name.bytes().chain([i as u8]) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        chunk.copy_from_slice(&h.to_le_bytes());
    }
    out
}

/// The error "kind" of a message: its words without numbers and quoted
/// parts, so that the summary can say how many different checks the cases
/// reached.
fn kind_of(msg: &str) -> String {
    let mut out = String::new();
    let mut quoted = false;
    for c in msg.chars() {
        match c {
            '\'' => quoted = !quoted,
            _ if quoted => {}
            c if c.is_ascii_digit() => {}
            c => out.push(c),
        }
        if out.len() >= 48 {
            break;
        }
    }
    out
}

struct Watchdog {
    current: Arc<Mutex<Option<(Instant, String)>>>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    fn start(name: &'static str) -> Self {
        let current: Arc<Mutex<Option<(Instant, String)>>> = Arc::default();
        let done = Arc::new(AtomicBool::new(false));
        let (c, d) = (current.clone(), done.clone());
        let thread = std::thread::spawn(move || {
            while !d.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                let guard = c.lock().unwrap_or_else(|e| e.into_inner());
                if let Some((t, input)) = guard.as_ref() {
                    if t.elapsed() > HANG_ABORT {
                        eprintln!("fuzz {name}: HANG: a case has run for {:?}; input: {input}", t.elapsed());
                        std::process::abort();
                    }
                }
            }
        });
        Self { current, done, thread: Some(thread) }
    }
    fn begin(&self, input: String) {
        *self.current.lock().unwrap_or_else(|e| e.into_inner()) = Some((Instant::now(), input));
    }
    fn end(&self) {
        *self.current.lock().unwrap_or_else(|e| e.into_inner()) = None;
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

thread_local! {
    /// Set while this thread runs a case: its panics are recorded, not printed.
    static IN_CASE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Where the last panic of a case happened.
    static PANIC_AT: std::cell::RefCell<String> = const { std::cell::RefCell::new(String::new()) };
}

/// Installs (once) a panic hook that keeps panics inside cases quiet (the
/// failure report carries them, with their location) and leaves every other
/// panic to the default hook.
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(|c| c.get()) {
                let at = info.location().map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column())).unwrap_or_default();
                PANIC_AT.with(|p| *p.borrow_mut() = at);
            } else {
                default(info);
            }
        }));
    });
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "<non-string panic>".into());
    format!("{msg} (at {})", PANIC_AT.with(|p| p.borrow().clone()))
}

/// Runs `check` on `cases(default_cases)` inputs of `strategy` from the
/// target's fixed seed. `check` returns the outcome, or `Err(why)` when the
/// oracle rejects it; a panic inside it, or a case over [`CASE_LIMIT`],
/// fails the target too. Panics (failing the test) with the shrunk input on
/// the first failure; prints the figures otherwise and returns them.
pub fn fuzz<S>(name: &'static str, default_cases: u32, strategy: S, check: impl Fn(&S::Value) -> Result<Outcome, String>) -> Summary
where
    S: Strategy,
    S::Value: Debug,
{
    let n = cases(default_cases);
    install_panic_hook();
    let config = Config {
        cases: n,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(seed()),
        max_shrink_iters: 4096,
        max_shrink_time: 60_000,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &target_seed(name)));
    let watchdog = Watchdog::start(name);
    let summary = Mutex::new(Summary::default());
    let kinds = Mutex::new(BTreeMap::<String, u64>::new());
    let shrinking = AtomicBool::new(false);
    let start = Instant::now();
    let result = runner.run(&strategy, |input| {
        watchdog.begin(format!("{input:?}"));
        let t = Instant::now();
        IN_CASE.with(|c| c.set(true));
        let out = catch_unwind(AssertUnwindSafe(|| check(&input)));
        IN_CASE.with(|c| c.set(false));
        let took = t.elapsed();
        watchdog.end();
        let out = match out {
            Ok(Ok(o)) => o,
            Ok(Err(why)) => {
                shrinking.store(true, Ordering::Relaxed);
                return Err(TestCaseError::fail(format!("oracle: {why}")));
            }
            Err(p) => {
                shrinking.store(true, Ordering::Relaxed);
                return Err(TestCaseError::fail(format!("PANIC: {}", panic_message(p.as_ref()))));
            }
        };
        if took > CASE_LIMIT {
            shrinking.store(true, Ordering::Relaxed);
            return Err(TestCaseError::fail(format!("HANG: the case took {took:?} (limit {CASE_LIMIT:?})")));
        }
        if !shrinking.load(Ordering::Relaxed) {
            let mut s = summary.lock().unwrap();
            s.cases += 1;
            s.slowest = s.slowest.max(took);
            match out {
                Outcome::Valid => s.valid += 1,
                Outcome::Refused(msg) => {
                    s.refused += 1;
                    *kinds.lock().unwrap().entry(kind_of(&msg)).or_default() += 1;
                }
            }
        }
        Ok(())
    });
    drop(watchdog);
    let mut s = summary.into_inner().unwrap();
    s.elapsed = start.elapsed();
    s.kinds = kinds.lock().unwrap().len();
    match result {
        Ok(()) => {
            eprintln!(
                "fuzz {name}: {} cases in {:.2} s (slowest {:.1} ms): {} valid, {} refused ({} kinds of error), 0 panics, 0 hangs",
                s.cases,
                s.elapsed.as_secs_f64(),
                s.slowest.as_secs_f64() * 1e3,
                s.valid,
                s.refused,
                s.kinds
            );
            if std::env::var_os("MVASSOC_FUZZ_KINDS").is_some() {
                for (k, n) in kinds.lock().unwrap().iter() {
                    eprintln!("fuzz {name}:   {n:6}  {k}");
                }
            }
            s
        }
        Err(TestError::Fail(why, input)) => {
            panic!("fuzz {name}: {why}\nminimal input: {input:?}\n(after {} passing cases, seed {})", s.cases, seed())
        }
        Err(TestError::Abort(why)) => panic!("fuzz {name}: aborted: {why}"),
    }
}

/// Checks an error message about a file: one line that starts with the
/// file's path (as `DatasetError` displays it).
pub fn names_file(msg: &str, path: &std::path::Path) -> Result<Outcome, String> {
    let want = format!("{}: ", path.display());
    if !msg.starts_with(&want) {
        return Err(format!("the error does not start with the file's path {want:?}: {msg:?}"));
    }
    if msg.contains('\n') || msg.contains('\r') {
        return Err(format!("the error is not one line: {msg:?}"));
    }
    if msg.len() <= want.len() {
        return Err(format!("the error says nothing after the path: {msg:?}"));
    }
    Ok(Outcome::Refused(msg[want.len()..].to_string()))
}

// ---------------------------------------------------------------------------
// Mutations

/// Numbers that parsers trip over.
pub const WEIRD_NUMBERS: &[&str] = &[
    "NaN", "nan", "-nan", "inf", "-inf", "+inf", "Infinity", "-Infinity", "1e999", "-1e999", "1e308",
    "1.7976931348623157e308", "-1.7976931348623157e308", "2e308", "5e-324", "1e-400", "0", "-0", "0.", "-0.0",
    "-1", "-2", "1", "6", "7", "8", "-9223372036854775808", "-9223372036854775809", "9223372036854775807",
    "9223372036854775808", "18446744073709551615", "18446744073709551616", "4294967295", "4294967296",
    "-4294967297", "123456789012345678901234567890123456789", "0x10", "1_000", "+1", "1e", "--1", "1..2", ".5",
    "5.", "", "00000001", "3.14159", "1e-7", "1E+2", "\u{661}", "1,5", "½",
];

/// What a format's structure-aware mutations insert: tokens and
/// open/close pairs for deep nesting.
#[derive(Clone, Copy, Debug)]
pub struct Grammar {
    /// JSON (balanced brackets, comma-separated) or XML (elements).
    pub json: bool,
    pub tokens: &'static [&'static str],
    pub nests: &'static [(&'static str, &'static str)],
}

/// "Billion laughs": entities expanding exponentially.
const LAUGHS: &str = "<!DOCTYPE d [<!ENTITY a \"aaaaaaaaaa\"><!ENTITY b \"&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;\"><!ENTITY c \"&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;\"><!ENTITY d \"&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;\"><!ENTITY e \"&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;\"><!ENTITY f \"&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;\"><!ENTITY g \"&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;\"><!ENTITY h \"&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;\">]>";

pub const XML: Grammar = Grammar {
    json: false,
    tokens: &[
        "<", ">", "</", "/>", "<a>", "</a>", "<data>", "</data>", "<rvec>", "</rvec>", "<tvec>", "</tvec>",
        "<camera_matrix>", "</camera_matrix>", "<distortion_coefficients>", "</distortion_coefficients>",
        "<rows>3</rows>", "<data>1 2 3</data>", "<![CDATA[1 2 3]]>", "<![CDATA[", "]]>", "<!-- c -->", "<!--",
        "&amp;", "&#0;", "&#x110000;", "&#65;", "&e;", "&", "<?xml version=\"1.0\"?>", "<?pi x?>", "\"", "'", "=",
        " type_id=\"opencv-matrix\"", " a=\"1\" a=\"2\"", "\u{feff}", "\0", "\r\n", "\t", "\u{2028}", "é", LAUGHS,
        "<!DOCTYPE opencv_storage>", "<!DOCTYPE d [<!ENTITY e \"&e;\">]>&e;", "<!DOCTYPE d [<!ENTITY e SYSTEM \"/etc/passwd\">]>",
        "<x:y xmlns:x=\"u\">", "<opencv_storage>", "</opencv_storage>",
    ],
    nests: &[("<a>", "</a>"), ("<data>", "</data>"), ("<rvec>", "</rvec>"), ("<!--", "-->"), ("<a b=\"", "\">")],
};

pub const JSON: Grammar = Grammar {
    json: true,
    tokens: &[
        "{", "}", "[", "]", ",", ":", "\"", "\\", "\\u0000", "\\ud800", "\\uDFFF", "\\n", "null", "true", "false",
        "{\"personID\":1,\"positionID\":2,\"views\":[]}", "\"viewNum\":", "\"xmin\":", "\"personID\":",
        "\"image_size\":", "\"cameras\":", "\"image_size\":\"1x1\",", "\"cameras\":[],", "-1", "1e999", "\u{feff}",
        "\0", "\r\n", "\t", "é", "/*c*/", "//", "'", "NaN", "[[[[[[[[", "]]]]]]]]", "{\"a\":{\"a\":", "\"\\n\"",
    ],
    nests: &[("[", "]"), ("{\"k\":", "}"), ("[{\"a\":", "}]")],
};

/// One edit of a file's bytes. Positions and indices are taken modulo the
/// file's current length (or count), so every mutation applies to any file.
#[derive(Clone, Debug)]
pub enum Mutation {
    /// XOR bytes at positions (keeping ASCII bytes ASCII when the flag is set).
    FlipBytes(Vec<(u32, u8)>, bool),
    /// Keep only the first `p` bytes.
    Truncate(u32),
    /// Repeat the `n`th element (a JSON object or array with a comma, an XML element).
    DuplicateElement(u32),
    /// Remove the `n`th element (with a neighbouring comma in JSON).
    RemoveElement(u32),
    /// Remove `len` bytes at `p`.
    DeleteRange(u32, u16),
    /// Remove the `n`th line.
    DeleteLine(u32),
    /// Repeat the `n`th line `times` more times.
    DuplicateLine(u32, u16),
    /// Swap two lines.
    SwapLines(u32, u32),
    /// Replace the `n`th number with a weird one.
    ReplaceNumber(u32, u8),
    /// Replace the `n`th number with a random float's text.
    RandomNumber(u32, f64),
    /// Replace the `n`th word (a tag, key or attribute name) with another.
    RenameWord(u32, String),
    /// Remove the `n`th word.
    RemoveWord(u32),
    /// Insert `depth` openers (then as many closers when `closed`) at `p`.
    Nest(u32, u8, u32, bool),
    /// Insert a run of one byte, `len` long, at `p` (a very long line or number).
    LongRun(u32, u8, u32),
    /// Insert a grammar token at `p`.
    InsertToken(u32, u8),
    /// Insert bytes at `p`.
    InsertBytes(u32, Vec<u8>),
    /// Copy `len` bytes from another seed (index, offset) to `p`.
    Splice(u32, u8, u32, u16),
}

fn spans(text: &[u8], is_start: impl Fn(u8) -> bool, is_cont: impl Fn(u8) -> bool) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        if is_start(text[i]) && (i == 0 || !is_cont(text[i - 1])) {
            let s = i;
            i += 1;
            while i < text.len() && is_cont(text[i]) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn number_spans(t: &[u8]) -> Vec<(usize, usize)> {
    spans(t, |b| b.is_ascii_digit() || b == b'-', |b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-'))
}

fn word_spans(t: &[u8]) -> Vec<(usize, usize)> {
    spans(t, |b| b.is_ascii_alphabetic() || b == b'_', |b| b.is_ascii_alphanumeric() || b == b'_')
}

fn line_spans(t: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut s = 0;
    for (i, &b) in t.iter().enumerate() {
        if b == b'\n' {
            out.push((s, i + 1));
            s = i + 1;
        }
    }
    if s < t.len() {
        out.push((s, t.len()));
    }
    out
}

/// The span of the `n`th element: in JSON an object or array (from its
/// opening bracket to the matching close, strings skipped), in XML an
/// element from `<name` to its matching `</name>` (or `/>`).
fn element(t: &[u8], n: u32, json: bool) -> Option<(usize, usize)> {
    if json {
        let opens: Vec<usize> = (0..t.len()).filter(|&i| t[i] == b'{' || t[i] == b'[').collect();
        let s = *opens.get(n as usize % opens.len().max(1))?;
        let (mut depth, mut in_str, mut esc) = (0usize, false, false);
        for (i, &c) in t.iter().enumerate().skip(s) {
            if in_str {
                match (esc, c) {
                    (true, _) => esc = false,
                    (false, b'\\') => esc = true,
                    (false, b'"') => in_str = false,
                    _ => {}
                }
                continue;
            }
            match c {
                b'"' => in_str = true,
                b'{' | b'[' => depth += 1,
                b'}' | b']' => {
                    depth -= 1;
                    if depth == 0 {
                        return Some((s, i + 1));
                    }
                }
                _ => {}
            }
        }
        None
    } else {
        let opens: Vec<usize> =
            (0..t.len().saturating_sub(1)).filter(|&i| t[i] == b'<' && (t[i + 1].is_ascii_alphabetic() || t[i + 1] == b'_')).collect();
        let s = *opens.get(n as usize % opens.len().max(1))?;
        let name_end = (s + 1..t.len()).find(|&i| !(t[i].is_ascii_alphanumeric() || matches!(t[i], b'_' | b':' | b'-' | b'.')))?;
        let name = &t[s + 1..name_end];
        let tag_end = (name_end..t.len()).find(|&i| t[i] == b'>')?;
        if t[tag_end - 1] == b'/' {
            return Some((s, tag_end + 1));
        }
        let mut depth = 1usize;
        let mut i = tag_end + 1;
        while i < t.len() {
            if t[i] == b'<' {
                let closing = t.get(i + 1) == Some(&b'/');
                let from = if closing { i + 2 } else { i + 1 };
                let after = from + name.len();
                if t.get(from..after) == Some(name) && t.get(after).is_some_and(|c| !c.is_ascii_alphanumeric() && *c != b'_') {
                    if closing {
                        depth -= 1;
                        if depth == 0 {
                            let end = (after..t.len()).find(|&k| t[k] == b'>')?;
                            return Some((s, end + 1));
                        }
                    } else {
                        depth += 1;
                    }
                }
            }
            i += 1;
        }
        None
    }
}

fn pick(spans: &[(usize, usize)], n: u32) -> Option<(usize, usize)> {
    (!spans.is_empty()).then(|| spans[n as usize % spans.len()])
}

fn at(len: usize, p: u32) -> usize {
    p as usize % (len + 1)
}

/// Inputs stay below this size (a long run or deep nest is clipped).
pub const MAX_LEN: usize = 2 << 20;

impl Mutation {
    /// Applies the mutation to `b`; `seeds` are the files splices copy from.
    pub fn apply(&self, b: &mut Vec<u8>, grammar: &Grammar, seeds: &[Vec<u8>]) {
        let len = b.len();
        match self {
            Mutation::FlipBytes(flips, ascii) => {
                if len > 0 {
                    for &(p, x) in flips {
                        b[p as usize % len] ^= if *ascii { (x & 0x7f).max(1) } else { x.max(1) };
                    }
                }
            }
            Mutation::DuplicateElement(n) => {
                if let Some((s, e)) = element(b, *n, grammar.json) {
                    let mut copy = b[s..e].to_vec();
                    if grammar.json {
                        copy.insert(0, b',');
                    }
                    b.splice(e..e, copy);
                }
            }
            Mutation::RemoveElement(n) => {
                if let Some((mut s, mut e)) = element(b, *n, grammar.json) {
                    if grammar.json {
                        // Take a neighbouring comma along, so the rest still parses.
                        if b.get(e) == Some(&b',') {
                            e += 1;
                        } else if s > 0 && b[s - 1] == b',' {
                            s -= 1;
                        }
                    }
                    b.drain(s..e);
                }
            }
            Mutation::Truncate(p) => b.truncate(at(len, *p)),
            Mutation::DeleteRange(p, n) => {
                let s = at(len, *p);
                let e = (s + *n as usize).min(len);
                b.drain(s..e);
            }
            Mutation::DeleteLine(n) => {
                if let Some((s, e)) = pick(&line_spans(b), *n) {
                    b.drain(s..e);
                }
            }
            Mutation::DuplicateLine(n, times) => {
                if let Some((s, e)) = pick(&line_spans(b), *n) {
                    let line = b[s..e].to_vec();
                    let times = (*times as usize).min(MAX_LEN / line.len().max(1));
                    let rep: Vec<u8> = line.iter().copied().cycle().take(line.len() * times).collect();
                    b.splice(e..e, rep);
                }
            }
            Mutation::SwapLines(x, y) => {
                let lines = line_spans(b);
                if let (Some(a), Some(c)) = (pick(&lines, *x), pick(&lines, *y)) {
                    let (a, c) = if a.0 <= c.0 { (a, c) } else { (c, a) };
                    if a != c {
                        let mut out = b[..a.0].to_vec();
                        out.extend_from_slice(&b[c.0..c.1]);
                        out.extend_from_slice(&b[a.1..c.0]);
                        out.extend_from_slice(&b[a.0..a.1]);
                        out.extend_from_slice(&b[c.1..]);
                        *b = out;
                    }
                }
            }
            Mutation::ReplaceNumber(n, w) => {
                if let Some((s, e)) = pick(&number_spans(b), *n) {
                    let w = WEIRD_NUMBERS[*w as usize % WEIRD_NUMBERS.len()];
                    b.splice(s..e, w.bytes());
                }
            }
            Mutation::RandomNumber(n, v) => {
                if let Some((s, e)) = pick(&number_spans(b), *n) {
                    b.splice(s..e, format!("{v:?}").into_bytes());
                }
            }
            Mutation::RenameWord(n, w) => {
                if let Some((s, e)) = pick(&word_spans(b), *n) {
                    b.splice(s..e, w.bytes());
                }
            }
            Mutation::RemoveWord(n) => {
                if let Some((s, e)) = pick(&word_spans(b), *n) {
                    b.drain(s..e);
                }
            }
            Mutation::Nest(p, k, depth, closed) => {
                let (open, close) = grammar.nests[*k as usize % grammar.nests.len()];
                let depth = (*depth as usize).min(MAX_LEN / (open.len() + close.len()));
                let mut ins = open.repeat(depth);
                if *closed {
                    ins.push_str(&close.repeat(depth));
                }
                let p = at(len, *p);
                b.splice(p..p, ins.into_bytes());
            }
            Mutation::LongRun(p, byte, n) => {
                let p = at(len, *p);
                b.splice(p..p, std::iter::repeat_n(*byte, (*n as usize).min(MAX_LEN)));
            }
            Mutation::InsertToken(p, t) => {
                let t = grammar.tokens[*t as usize % grammar.tokens.len()];
                let p = at(len, *p);
                b.splice(p..p, t.bytes());
            }
            Mutation::InsertBytes(p, bytes) => {
                let p = at(len, *p);
                b.splice(p..p, bytes.iter().copied());
            }
            Mutation::Splice(p, seed, from, n) => {
                if !seeds.is_empty() {
                    let src = &seeds[*seed as usize % seeds.len()];
                    let s = at(src.len(), *from);
                    let e = (s + *n as usize).min(src.len());
                    let p = at(len, *p);
                    b.splice(p..p, src[s..e].iter().copied());
                }
            }
        }
        if b.len() > MAX_LEN {
            b.truncate(MAX_LEN);
        }
    }
}

fn word() -> impl Strategy<Value = String> {
    prop_oneof![
        proptest::collection::vec(proptest::sample::select(b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789-:.".to_vec()), 0..12)
            .prop_map(|v| String::from_utf8(v).unwrap()),
        proptest::sample::select(vec![
            "data", "rvec", "tvec", "camera_matrix", "distortion_coefficients", "rows", "cols", "dt", "personID",
            "positionID", "views", "viewNum", "xmin", "ymin", "xmax", "ymax", "image_size", "cameras", "opencv_storage",
            "Data", "RVEC", "personId", "viewnum", "x:data", "xml",
        ])
        .prop_map(String::from),
    ]
}

/// One mutation, weighted towards the structure-aware kinds.
pub fn mutation() -> impl Strategy<Value = Mutation> {
    let pos = any::<u32>;
    prop_oneof![
        3 => (proptest::collection::vec((pos(), any::<u8>()), 1..8), proptest::bool::weighted(0.85))
            .prop_map(|(f, a)| Mutation::FlipBytes(f, a)),
        3 => pos().prop_map(Mutation::DuplicateElement),
        3 => pos().prop_map(Mutation::RemoveElement),
        2 => pos().prop_map(Mutation::Truncate),
        1 => (pos(), 1..64u16).prop_map(|(p, n)| Mutation::DeleteRange(p, n)),
        2 => pos().prop_map(Mutation::DeleteLine),
        2 => (pos(), prop_oneof![1..4u16, 4..2000u16]).prop_map(|(n, t)| Mutation::DuplicateLine(n, t)),
        1 => (pos(), pos()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        4 => (pos(), any::<u8>()).prop_map(|(n, w)| Mutation::ReplaceNumber(n, w)),
        1 => (pos(), any::<f64>()).prop_map(|(n, v)| Mutation::RandomNumber(n, v)),
        3 => (pos(), word()).prop_map(|(n, w)| Mutation::RenameWord(n, w)),
        2 => pos().prop_map(Mutation::RemoveWord),
        1 => (pos(), any::<u8>(), prop_oneof![1..200u32, 200..200_000u32], any::<bool>())
            .prop_map(|(p, k, d, c)| Mutation::Nest(p, k, d, c)),
        1 => (pos(), proptest::sample::select(b"1 0a<\"[-.e\n".to_vec()), prop_oneof![1..1000u32, 1000..1_500_000u32])
            .prop_map(|(p, c, n)| Mutation::LongRun(p, c, n)),
        3 => (pos(), any::<u8>()).prop_map(|(p, t)| Mutation::InsertToken(p, t)),
        1 => (pos(), proptest::collection::vec(any::<u8>(), 1..32)).prop_map(|(p, v)| Mutation::InsertBytes(p, v)),
        1 => (pos(), any::<u8>(), pos(), 1..256u16).prop_map(|(p, s, f, n)| Mutation::Splice(p, s, f, n)),
    ]
}

/// A fuzz input derived from seed files.
#[derive(Clone, Debug)]
pub enum Input {
    /// Random bytes.
    Random(Vec<u8>),
    /// Random grammar tokens, numbers and bytes strung together.
    Tokens(Vec<(u8, u8)>),
    /// A seed file with mutations applied in order.
    Mutated(u8, Vec<Mutation>),
}

/// Random bytes (1 in 9), random ASCII (1 in 9), token soup (1 in 9), or 1-4 stacked mutations of a seed.
pub fn input() -> impl Strategy<Value = Input> {
    prop_oneof![
        1 => proptest::collection::vec(any::<u8>(), 0..2048).prop_map(Input::Random),
        1 => proptest::collection::vec(0..128u8, 0..2048).prop_map(Input::Random),
        1 => proptest::collection::vec((any::<u8>(), any::<u8>()), 0..64).prop_map(Input::Tokens),
        6 => (any::<u8>(), proptest::collection::vec(mutation(), 1..5)).prop_map(|(s, m)| Input::Mutated(s, m)),
    ]
}

impl Input {
    /// The bytes of this input.
    pub fn bytes(&self, grammar: &Grammar, seeds: &[Vec<u8>]) -> Vec<u8> {
        match self {
            Input::Random(b) => b.clone(),
            Input::Tokens(t) => {
                let mut out = Vec::new();
                for &(kind, i) in t {
                    match kind % 4 {
                        0 | 1 => out.extend_from_slice(grammar.tokens[i as usize % grammar.tokens.len()].as_bytes()),
                        2 => out.extend_from_slice(WEIRD_NUMBERS[i as usize % WEIRD_NUMBERS.len()].as_bytes()),
                        _ => out.push(i & 0x7f),
                    }
                }
                out
            }
            Input::Mutated(s, muts) => {
                let mut b = seeds[*s as usize % seeds.len()].clone();
                for m in muts {
                    m.apply(&mut b, grammar, seeds);
                }
                b
            }
        }
    }
}

/// A command-line value: tokens of `alphabet`, or an arbitrary string
/// (without NUL, which no argument can hold).
pub fn value_string(alphabet: &'static [&'static str]) -> impl Strategy<Value = String> {
    prop_oneof![
        4 => proptest::collection::vec(proptest::sample::select(alphabet), 0..8).prop_map(|v| v.concat()),
        1 => any::<String>().prop_map(|s| s.replace('\0', "")),
        1 => (proptest::sample::select(alphabet), 1..5000usize).prop_map(|(t, n)| t.repeat(n)),
    ]
}
