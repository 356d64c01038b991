//! Fuzz suite of the correspondence cache's reader and the pipeline's value
//! parser (issue 15, item 1): a mutated cache entry is never a panic or a
//! hang, and is either a hit whose bytes are exactly what `encode` writes for
//! it, or "invalid" with a reason that names the entry's file. Mutations are
//! byte-level (flips, truncation, insertions, splices) and structural (the
//! version, key length, count and floats of the header and payload set to
//! edge values), with the checksum recomputed in most cases so that the
//! checks behind it are reached.
//!
//! `cargo test` runs a fixed-seed slice; the long run is
//! `MVASSOC_FUZZ_CASES=10000 cargo test --release -p mvassoc-pipeline --test fuzz_cache`
//! (cases per target; see BENCHMARKS.md, "Fuzzing (issue 15)").

#[path = "../../datasets/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{fuzz, mutation, names_file, value_string, Mutation, Outcome, JSON};
use mvassoc_correspondence::Correspondence;
use mvassoc_pipeline::cache::{encode, CacheKey, CorrespondenceCache, Lookup};
use mvassoc_pipeline::method::Method;
use proptest::prelude::*;
use sha2::{Digest, Sha256};

fn key() -> CacheKey {
    CacheKey::new(["/data/C1/00000000.png:1024:1700000000", "/data/C4/00000000.png:1024:1700000000"], "xfeat-sparse-v1", "1280x720|100|abc")
}

fn other_key() -> CacheKey {
    CacheKey::new(["/data/C1/00000005.png:1024:1700000000", "/data/C4/00000005.png:1024:1700000000"], "loftr", "1280x720|100")
}

fn corrs(n: usize) -> Vec<Correspondence> {
    (0..n)
        .map(|i| {
            let v = i as f32;
            Correspondence { pa: [v, v * 0.5], pb: [1279.0 - v, 719.5], confidence: (i % 10) as f32 / 10.0 }
        })
        .collect()
}

/// Entries as the cache writes them: this key's (0, 1, 3, 50 and 300
/// correspondences, special floats) and another key's.
fn seeds() -> Vec<Vec<u8>> {
    let special = vec![
        Correspondence { pa: [f32::NAN, f32::INFINITY], pb: [f32::NEG_INFINITY, -0.0], confidence: f32::MAX },
        Correspondence { pa: [f32::MIN_POSITIVE, 1e-45], pb: [0.0, 0.0], confidence: 1.0 },
    ];
    let mut out: Vec<Vec<u8>> = [0, 1, 3, 50, 300].iter().map(|&n| encode(&key(), &corrs(n))).collect();
    out.push(encode(&key(), &special));
    out.push(encode(&other_key(), &corrs(3)));
    out
}

/// A count field value.
#[derive(Clone, Debug)]
enum Count {
    Value(u64),
    /// The true count plus a small delta.
    Near(i8),
    /// A count whose product with 20 wraps around to the payload's true
    /// length (`true count + k * 2^62`).
    WrapsToLength(u8),
}

/// One edit of an entry.
#[derive(Clone, Debug)]
enum Edit {
    Bytes(Mutation),
    Version(u32),
    KeyLength(u32),
    Count(Count),
    /// Set one payload float (index into the payload, special value).
    Float(u32, u8),
    /// Append bytes at the end (after the checksum).
    Append(Vec<u8>),
}

const FLOATS: [f32; 8] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, f32::MIN, -1.0, 1e30, 0.0];

fn edit() -> impl Strategy<Value = Edit> {
    let special_u32 = prop_oneof![Just(0u32), Just(1), Just(2), Just(u32::MAX), Just(u32::MAX - 15), Just(1 << 31), any::<u32>()];
    let count = prop_oneof![
        any::<u64>().prop_map(Count::Value),
        prop_oneof![
            Just(0u64),
            Just(u64::MAX),
            Just(u64::MAX / 20),
            Just(u64::MAX / 20 + 1),
            Just(0x0ccc_cccc_cccc_cccd),
            Just(1 << 61),
            Just(usize::MAX as u64 / 2),
        ]
        .prop_map(Count::Value),
        (-3..=3i8).prop_map(Count::Near),
        (1..=3u8).prop_map(Count::WrapsToLength),
    ];
    prop_oneof![
        4 => mutation().prop_map(Edit::Bytes),
        1 => special_u32.clone().prop_map(Edit::Version),
        2 => special_u32.prop_map(Edit::KeyLength),
        4 => count.prop_map(Edit::Count),
        2 => (any::<u32>(), 0..FLOATS.len() as u8).prop_map(|(i, f)| Edit::Float(i, f)),
        1 => proptest::collection::vec(any::<u8>(), 1..64).prop_map(Edit::Append),
    ]
}

/// The header's layout in an entry of `key_len` key bytes.
struct Layout {
    count_at: usize,
    data_at: usize,
}

fn layout(key_len: usize) -> Layout {
    Layout { count_at: 16 + key_len, data_at: 16 + key_len + 8 }
}

fn put(b: &mut [u8], at: usize, v: &[u8]) {
    if at + v.len() <= b.len() {
        b[at..at + v.len()].copy_from_slice(v);
    }
}

/// Applies the edits to a seed entry whose key has `key_len` bytes, then
/// recomputes the checksum when `reseal`.
fn build(seed: &[u8], key_len: usize, edits: &[Edit], reseal: bool, all: &[Vec<u8>]) -> Vec<u8> {
    let mut b = seed.to_vec();
    let l = layout(key_len);
    let true_count = (seed.len().saturating_sub(l.data_at + 32) / 20) as u64;
    for e in edits {
        match e {
            Edit::Bytes(m) => m.apply(&mut b, &JSON, all),
            Edit::Version(v) => put(&mut b, 8, &v.to_le_bytes()),
            Edit::KeyLength(v) => put(&mut b, 12, &v.to_le_bytes()),
            Edit::Count(c) => {
                let v = match c {
                    Count::Value(v) => *v,
                    Count::Near(d) => true_count.wrapping_add(*d as i64 as u64),
                    Count::WrapsToLength(k) => true_count.wrapping_add((*k as u64) << 62),
                };
                put(&mut b, l.count_at, &v.to_le_bytes());
            }
            Edit::Float(i, f) => {
                let n = b.len().saturating_sub(l.data_at + 32) / 4;
                if n > 0 {
                    put(&mut b, l.data_at + 4 * (*i as usize % n), &FLOATS[*f as usize].to_le_bytes());
                }
            }
            Edit::Append(v) => b.extend_from_slice(v),
        }
    }
    if reseal && b.len() >= 32 {
        let body = b.len() - 32;
        let digest = Sha256::digest(&b[..body]);
        b[body..].copy_from_slice(&digest);
    }
    b
}

#[test]
fn fuzz_cache_entries() {
    let dir = tempfile::tempdir().unwrap();
    let cache = CorrespondenceCache::new(dir.path());
    let key = key();
    let path = cache.path(&key);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let seeds = seeds();
    let lens: Vec<usize> = (0..seeds.len()).map(|i| if i + 1 == seeds.len() { other_key().0.len() } else { key.0.len() }).collect();
    let case = (any::<u8>(), proptest::collection::vec(edit(), 0..4), proptest::bool::weighted(0.8));
    fuzz("cache_entries", 600, case, |(s, edits, reseal)| {
        let i = *s as usize % seeds.len();
        let bytes = build(&seeds[i], lens[i], edits, *reseal, &seeds);
        std::fs::write(&path, &bytes).unwrap();
        match cache.get(&key) {
            Lookup::Hit(c) => {
                if encode(&key, &c) != bytes {
                    return Err(format!("a hit of {} correspondences from bytes that encode does not write", c.len()));
                }
                Ok(Outcome::Valid)
            }
            Lookup::Invalid(msg) => names_file(&msg, &path),
            Lookup::Miss => Err("an existing entry was a miss".into()),
        }
    });
}

#[test]
fn fuzz_method_names() {
    let tokens: &'static [&'static str] =
        &["m4", "M5", "geometric", "+", "fused", "m4+geometric", "M5+GEOMETRIC", " ", "İ", "ſ", "K", "\u{feff}", "m"];
    fuzz("method", 300, value_string(tokens), |s: &String| match s.parse::<Method>() {
        Ok(m) => {
            if !m.to_string().eq_ignore_ascii_case(s) || s.parse::<Method>() != Ok(m) {
                return Err(format!("'{s}' gave {m}"));
            }
            Ok(Outcome::Valid)
        }
        Err(msg) => {
            if !msg.contains(s.as_str()) {
                return Err(format!("the error does not quote the value: {msg:?}"));
            }
            Ok(Outcome::Refused(msg))
        }
    });
}
