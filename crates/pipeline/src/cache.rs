//! The on-disk correspondence cache (docs/METHOD.md §2.3: matching runs once per
//! dataset, matcher, resolution, pair and frame; every configuration reuses
//! it).
//!
//! One file per entry, written atomically, so an interrupted run loses only
//! the entry in flight and resumes where it stopped. File format (version 1,
//! little-endian):
//!
//! ```text
//! b"MVACORR\0" | u32 version | u32 key length | key (UTF-8)
//! | u64 count | count x (f32 pa.x, pa.y, pb.x, pb.y, confidence)
//! | sha256 of all the bytes before it (32 bytes)
//! ```
//!
//! The full key is stored and compared, so a foreign entry (a hash
//! collision, a file copied from elsewhere) is never used; a bad checksum,
//! truncation or wrong version means "recompute".
//!
//! Several processes may share one cache folder. Entries are only ever
//! renamed into place whole, so a reader never sees a torn one; and an entry
//! is computed by one process at a time: whoever computes it holds an
//! advisory exclusive lock (`flock`, through `fs4`) on `<entry>.lock` beside
//! it, and whoever finds that lock held waits for it and then reads the entry
//! the holder wrote ([`CorrespondenceCache::try_lock`],
//! [`CorrespondenceCache::lock`]). Stale locks cannot exist: the operating
//! system releases the lock when its holder's process ends, however it ends
//! (SIGKILL included), so a lock file left behind by a dead process is not
//! locked; its mere existence means nothing.

use mvassoc_correspondence::Correspondence;
use mvassoc_datasets::DatasetError;
use sha2::{Digest, Sha256};
use std::fs::File;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"MVACORR\0";
pub const FORMAT_VERSION: u32 = 1;

/// Everything the correspondences of one (pair, frame) depend on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CacheKey(pub String);

impl CacheKey {
    /// `images`: a stamp per input image (path, length, modification time);
    /// `matcher`: the matcher's fingerprint (weights hash + configuration);
    /// `geometry`: working size, plane height and calibration hash (the masks).
    pub fn new(images: [&str; 2], matcher: &str, geometry: &str) -> Self {
        CacheKey(format!("v{FORMAT_VERSION}|a={}|b={}|matcher={matcher}|geometry={geometry}", images[0], images[1]))
    }
    fn file_name(&self) -> String {
        hex(&Sha256::digest(self.0.as_bytes()))
    }
}

/// What a lookup found.
#[derive(Debug, PartialEq)]
pub enum Lookup {
    Hit(Vec<Correspondence>),
    Miss,
    /// An entry existed but was unusable (and will be overwritten); says why.
    Invalid(String),
}

/// A folder of cache entries.
#[derive(Clone, Debug)]
pub struct CorrespondenceCache {
    pub dir: PathBuf,
}

impl CorrespondenceCache {
    /// The default folder: `$MVASSOC_CACHE_DIR`, else the XDG cache
    /// (`$XDG_CACHE_HOME/mvassoc/correspondences`, `~/.cache/...`).
    pub fn default_dir() -> PathBuf {
        if let Some(d) = std::env::var_os("MVASSOC_CACHE_DIR") {
            return PathBuf::from(d);
        }
        let base = std::env::var_os("XDG_CACHE_HOME")
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
            .unwrap_or_else(|| PathBuf::from(".cache"));
        base.join("mvassoc/correspondences")
    }

    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    pub fn path(&self, key: &CacheKey) -> PathBuf {
        let name = key.file_name();
        self.dir.join(&name[..2]).join(format!("{name}.mvc"))
    }

    pub fn get(&self, key: &CacheKey) -> Lookup {
        let p = self.path(key);
        match std::fs::read(&p) {
            Ok(bytes) => match decode(&bytes, key) {
                Ok(c) => Lookup::Hit(c),
                Err(why) => Lookup::Invalid(format!("{}: {why}", p.display())),
            },
            Err(_) => Lookup::Miss,
        }
    }

    pub fn put(&self, key: &CacheKey, corrs: &[Correspondence]) -> Result<(), DatasetError> {
        let p = self.path(key);
        mvassoc_datasets::io::create_dir_all(p.parent().unwrap())?;
        mvassoc_datasets::io::write_atomic(&p, &encode(key, corrs))
    }

    /// The lock file of an entry: `<entry>.lock` beside it.
    pub fn lock_path(&self, key: &CacheKey) -> PathBuf {
        let mut p = self.path(key).into_os_string();
        p.push(".lock");
        PathBuf::from(p)
    }

    fn open_lock(&self, key: &CacheKey) -> Result<(File, PathBuf), DatasetError> {
        let p = self.lock_path(key);
        mvassoc_datasets::io::create_dir_all(p.parent().unwrap())?;
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&p)
            .map_err(|e| DatasetError::new(&p, format!("cannot open the cache entry's lock file: {e}")))?;
        Ok((f, p))
    }

    /// The entry's lock if no other process (or thread) holds it, else `None`.
    pub fn try_lock(&self, key: &CacheKey) -> Result<Option<EntryLock>, DatasetError> {
        let (file, path) = self.open_lock(key)?;
        match fs4::FileExt::try_lock(&file) {
            Ok(()) => Ok(Some(EntryLock { file, path })),
            Err(fs4::TryLockError::WouldBlock) => Ok(None),
            Err(fs4::TryLockError::Error(e)) => Err(DatasetError::new(&path, format!("cannot lock: {e}"))),
        }
    }

    /// The entry's lock, waiting while another process (or thread) holds it.
    pub fn lock(&self, key: &CacheKey) -> Result<EntryLock, DatasetError> {
        let (file, path) = self.open_lock(key)?;
        fs4::FileExt::lock(&file).map_err(|e| DatasetError::new(&path, format!("cannot lock: {e}")))?;
        Ok(EntryLock { file, path })
    }
}

/// An entry's exclusive lock, held until dropped (or until the process
/// ends). Whoever holds it looks the entry up again before computing it:
/// the previous holder may have written it.
#[derive(Debug)]
pub struct EntryLock {
    file: File,
    path: PathBuf,
}

impl EntryLock {
    /// Releases the lock once the entry is in place (written by the holder,
    /// or found written by the previous one), removing the lock file first. Removing it while still holding it is safe: a process that
    /// opened the old file waits on it and then finds the entry, and one that
    /// opens a new file after the removal finds the entry too, since the
    /// entry was in place before either could lock. (Without an entry, the
    /// lock file is simply left; an unheld lock file is free.)
    pub fn release_written(self) {
        let _ = std::fs::remove_file(&self.path);
        drop(self.file);
    }
}

pub fn encode(key: &CacheKey, corrs: &[Correspondence]) -> Vec<u8> {
    let mut b = Vec::with_capacity(64 + key.0.len() + corrs.len() * 20);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    b.extend_from_slice(&(key.0.len() as u32).to_le_bytes());
    b.extend_from_slice(key.0.as_bytes());
    b.extend_from_slice(&(corrs.len() as u64).to_le_bytes());
    for c in corrs {
        for v in [c.pa[0], c.pa[1], c.pb[0], c.pb[1], c.confidence] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    let digest = Sha256::digest(&b);
    b.extend_from_slice(&digest);
    b
}

pub fn decode(bytes: &[u8], key: &CacheKey) -> Result<Vec<Correspondence>, String> {
    if bytes.len() < 8 + 4 + 4 + 8 + 32 || &bytes[..8] != MAGIC {
        return Err("not a correspondence cache entry".into());
    }
    let (body, digest) = bytes.split_at(bytes.len() - 32);
    if Sha256::digest(body).as_slice() != digest {
        return Err("checksum mismatch (corrupted entry)".into());
    }
    let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(format!("format version {version}, expected {FORMAT_VERSION}"));
    }
    let klen = u32_at(12) as usize;
    let kend = 16 + klen;
    if body.len() < kend + 8 {
        return Err("truncated".into());
    }
    if &body[16..kend] != key.0.as_bytes() {
        return Err("entry belongs to another key".into());
    }
    let n = u64::from_le_bytes(body[kend..kend + 8].try_into().unwrap());
    let data = &body[kend + 8..];
    // Checked: a huge count made `n * 20` overflow (a panic in debug builds;
    // in release it wrapped, and a count that wrapped to the payload's length
    // read past it).
    let n = match usize::try_from(n).ok().filter(|n| n.checked_mul(20) == Some(data.len())) {
        Some(n) => n,
        None => return Err("length does not match its count".into()),
    };
    let f = |o: usize| f32::from_le_bytes(data[o..o + 4].try_into().unwrap());
    // A matcher's values are finite; a NaN or an infinity (an entry crafted with
    // a valid checksum) would reach the affinities as a NaN mass (issue 15.4).
    if (0..n * 5).any(|k| !f(4 * k).is_finite()) {
        return Err("non-finite coordinate or confidence".into());
    }
    Ok((0..n)
        .map(|k| {
            let o = k * 20;
            Correspondence { pa: [f(o), f(o + 4)], pb: [f(o + 8), f(o + 12)], confidence: f(o + 16) }
        })
        .collect())
}

/// A cheap identity of an input file: path, length and modification time.
/// A re-rendered or replaced image changes it.
pub fn file_stamp(p: &Path) -> String {
    let canon = p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    match std::fs::metadata(p) {
        Ok(m) => {
            let mtime = m
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos());
            format!("{}:{}:{}", canon.display(), m.len(), mtime)
        }
        Err(_) => format!("{}:missing", canon.display()),
    }
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<Correspondence> {
        vec![
            Correspondence { pa: [1.5, 2.0], pb: [3.0, 4.25], confidence: 0.5 },
            Correspondence { pa: [10.0, 20.0], pb: [30.0, 40.0], confidence: 1.0 },
        ]
    }

    #[test]
    fn round_trip_and_detection_of_bad_entries() {
        let dir = tempfile::tempdir().unwrap();
        let cache = CorrespondenceCache::new(dir.path());
        let key = CacheKey::new(["a.png:1:2", "b.png:1:2"], "xfeat", "1280x720");
        assert_eq!(cache.get(&key), Lookup::Miss);
        cache.put(&key, &sample()).unwrap();
        assert_eq!(cache.get(&key), Lookup::Hit(sample()));
        // Flip one byte of the payload: detected.
        let p = cache.path(&key);
        let mut bytes = std::fs::read(&p).unwrap();
        let mid = bytes.len() - 40;
        bytes[mid] ^= 0x40;
        std::fs::write(&p, &bytes).unwrap();
        assert!(matches!(cache.get(&key), Lookup::Invalid(w) if w.contains("checksum")));
        // Truncated: detected.
        std::fs::write(&p, &bytes[..20]).unwrap();
        assert!(matches!(cache.get(&key), Lookup::Invalid(_)));
        // An entry written for another key, put in this key's place: detected.
        let other = CacheKey::new(["a.png:1:2", "b.png:1:2"], "xfeat-other-config", "1280x720");
        std::fs::write(&p, encode(&other, &sample())).unwrap();
        assert!(matches!(cache.get(&key), Lookup::Invalid(w) if w.contains("another key")));
        // A checksum-valid entry holding a NaN or an infinity: detected.
        for bad in [f32::NAN, f32::INFINITY] {
            let mut c = sample();
            c[1].pb[0] = bad;
            std::fs::write(&p, encode(&key, &c)).unwrap();
            assert!(matches!(cache.get(&key), Lookup::Invalid(w) if w.contains("non-finite")));
        }
        // Another matcher configuration never finds this entry.
        cache.put(&key, &sample()).unwrap();
        assert_eq!(cache.get(&other), Lookup::Miss);
        assert!(cache.get(&key) == Lookup::Hit(sample()));
    }

    #[test]
    fn a_count_whose_length_overflows_is_invalid_not_a_panic() {
        // Found by the fuzz suite (tests/fuzz_cache.rs): an entry with a valid
        // checksum and a count near 2^64 / 20 overflowed `n * 20`.
        let key = CacheKey::new(["a.png:1:2", "b.png:1:2"], "xfeat", "1280x720");
        let good = encode(&key, &sample());
        let count_at = 16 + key.0.len();
        for n in [u64::MAX / 20 + 1, u64::MAX, 2 + (1 << 62), 2 + (3 << 62)] {
            let mut b = good.clone();
            b[count_at..count_at + 8].copy_from_slice(&n.to_le_bytes());
            let body = b.len() - 32;
            let digest = Sha256::digest(&b[..body]);
            b[body..].copy_from_slice(&digest);
            assert_eq!(decode(&b, &key), Err("length does not match its count".to_string()), "count {n}");
        }
        assert_eq!(decode(&good, &key), Ok(sample()));
    }
}
