//! The persistent cache: node results on disk, content-addressed by the engine's cache key,
//! so that a new process recomputes only what changed.
//!
//! Layout: `DIR/v1/entries/ab/<key>.entry`, one file per entry, and `DIR/v1/tmp/` for files
//! being written. An entry file is
//!
//! ```text
//! magic "SMPLCACH" | format u32 | header length u32 | header | header checksum u64 | payloads
//! header = key u128 | kind str | outputs u32 | per output: type str, fingerprint u128,
//!          offset u64, length u64, checksum u64
//! ```
//!
//! Invariants:
//! - An entry is written to a unique temporary file, fsynced, then renamed into place (and
//!   the directory fsynced): a reader sees a whole entry or none, whatever kills the writer.
//!   Several processes can share one directory: writers never write the same file, and two
//!   writers of one key rename equal content over each other.
//! - Nothing is trusted: a wrong magic, another format version, a bad checksum, a length that
//!   does not match the file or a key that does not match the name make the entry a miss
//!   (it is deleted), never a wrong value.
//! - The size is bounded: after each write, least-recently-used entries (by modification
//!   time, refreshed on every hit) are evicted until the total is under the limit.

use std::collections::{BTreeMap, HashSet};
use std::fs::{self, File};
use std::hash::Hasher;
use std::io::{self, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime};

use sample_engine::codec::{ByteReader, ByteWriter};
use sample_engine::store::Decode;
use sample_engine::value::FingerprintHasher;
use sample_engine::{Fingerprint, Payload, Store, StoreError, StoredOutput, Value};

/// The on-disk format version: entries of another version are ignored.
pub const FORMAT: u32 = 2;
const MAGIC: &[u8; 8] = b"SMPLCACH";
/// Bytes before the header: magic, format, header length.
const PREFIX: usize = 16;
/// Headers are small; a larger length is corruption.
const MAX_HEADER: u32 = 1 << 20;
/// Temporary files older than this are from a writer that died and are removed.
/// (A live writer's file changes all the time: it streams one entry.)
const STALE_TMP: Duration = Duration::from_secs(300);
/// The default size bound.
pub const DEFAULT_LIMIT: u64 = 4 << 30;

/// A cache directory.
pub struct DiskCache {
    root: PathBuf,
    limit: u64,
    counter: AtomicU64,
    /// The entries the current evaluation looked up or wrote: never evicted by it.
    working: Mutex<HashSet<PathBuf>>,
}

/// What `sample cache stats` shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Readable entries.
    pub entries: usize,
    /// Their total size in bytes.
    pub bytes: u64,
    /// Entries and bytes per node kind.
    pub by_kind: BTreeMap<String, (usize, u64)>,
    /// Files that are not valid entries (they are removed when next looked up).
    pub unreadable: usize,
    /// The size bound.
    pub limit: u64,
}

/// One output as the header records it.
struct OutputRecord {
    ty: String,
    fingerprint: Fingerprint,
    offset: u64,
    len: u64,
    checksum: u64,
}

struct Header {
    key: Fingerprint,
    kind: String,
    outputs: Vec<OutputRecord>,
}

fn checksum(bytes: &[u8]) -> u64 {
    let mut h = FingerprintHasher::default();
    h.write(bytes);
    h.finish()
}

/// Why the cache could not do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// A file or folder of the cache could not be read, written or created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: io::Error,
    },
    /// An entry is not what this program wrote (truncated, flipped, another format): it is
    /// dropped and its node recomputed.
    #[error("{}: {why}", path.display())]
    Corrupt {
        /// The entry's file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// An entry would have a header beyond the format's bound.
    #[error("an entry of kind `{kind}` would have a header of more than {MAX_HEADER} bytes")]
    HeaderTooLarge {
        /// The node kind it was for.
        kind: String,
    },
}

fn io_err(path: &Path, source: io::Error) -> CacheError {
    CacheError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Reads and checks an entry's header; the file must be exactly as long as it says.
fn read_header(path: &Path) -> Result<Header, CacheError> {
    let mut file = File::open(path).map_err(|e| io_err(path, e))?;
    let len = file.metadata().map_err(|e| io_err(path, e))?.len();
    parse_header(&mut file, len).map_err(|why| CacheError::Corrupt {
        path: path.to_owned(),
        why,
    })
}

/// The header of an open entry of `len` bytes, checked against its length and checksum.
fn parse_header(file: &mut File, len: u64) -> Result<Header, String> {
    let mut prefix = [0u8; PREFIX];
    file.read_exact(&mut prefix)
        .map_err(|_| "shorter than an entry's prefix".to_owned())?;
    if &prefix[..8] != MAGIC {
        return Err("not a cache entry".into());
    }
    let format = u32::from_le_bytes(prefix[8..12].try_into().expect("4 bytes"));
    if format != FORMAT {
        return Err(format!("format version {format}, this program reads {FORMAT}"));
    }
    let header_len = u32::from_le_bytes(prefix[12..16].try_into().expect("4 bytes"));
    if header_len > MAX_HEADER || PREFIX as u64 + u64::from(header_len) + 8 > len {
        return Err(format!("header length {header_len} does not fit the {len}-byte file"));
    }
    let mut header = vec![0u8; header_len as usize + 8];
    file.read_exact(&mut header).map_err(|e| e.to_string())?;
    let (body, sum) = header.split_at(header_len as usize);
    if checksum(body) != u64::from_le_bytes(sum.try_into().expect("8 bytes")) {
        return Err("header checksum mismatch".into());
    }
    let mut r = ByteReader::new(body);
    let (key, kind, outputs) = (|| -> Result<_, sample_engine::CodecError> {
        let key = Fingerprint(r.u128()?);
        let kind = r.str()?;
        let n = r.u32()?;
        let mut outputs = Vec::new();
        for _ in 0..n {
            outputs.push(OutputRecord {
                ty: r.str()?,
                fingerprint: Fingerprint(r.u128()?),
                offset: r.u64()?,
                len: r.u64()?,
                checksum: r.u64()?,
            });
        }
        r.finish()?;
        Ok((key, kind, outputs))
    })()
    .map_err(|e| e.to_string())?;
    let mut at = PREFIX as u64 + u64::from(header_len) + 8;
    for o in &outputs {
        if o.offset != at {
            return Err("payloads are not contiguous".into());
        }
        at = at.checked_add(o.len).ok_or("payload length overflows")?;
    }
    if at != len {
        return Err(format!("the file has {len} bytes, its header accounts for {at}"));
    }
    Ok(Header { key, kind, outputs })
}

/// Entries of another format version can never be read again (their keys are other
/// fingerprints): their folders (`v1/` beside `v2/`, each with `entries/`) are removed rather
/// than left to hold disk space the size bound no longer counts.
fn remove_other_formats(dir: &Path) {
    let Ok(listing) = fs::read_dir(dir) else { return };
    for e in listing.flatten() {
        let name = e.file_name();
        let other = name
            .to_str()
            .and_then(|n| n.strip_prefix('v'))
            .and_then(|n| n.parse::<u32>().ok())
            .is_some_and(|n| n != FORMAT);
        if other && e.path().join("entries").is_dir() {
            let _ = fs::remove_dir_all(e.path());
        }
    }
}

impl DiskCache {
    /// Opens (creating) a cache directory with a size bound in bytes. Temporary files left
    /// by writers that died long ago are removed.
    pub fn open(dir: &Path, limit: u64) -> Result<Self, CacheError> {
        let root = dir.join(format!("v{FORMAT}"));
        for d in [root.join("entries"), root.join("tmp")] {
            fs::create_dir_all(&d).map_err(|e| io_err(&d, e))?;
        }
        remove_other_formats(dir);
        // Tell backup tools and git that this is a cache.
        let tag = dir.join("CACHEDIR.TAG");
        if !tag.exists() {
            let _ = fs::write(
                &tag,
                "Signature: 8a477f597d28d172789f06886806bc55\n# sample's node cache: safe to delete.\n",
            );
        }
        let ignore = dir.join(".gitignore");
        if !ignore.exists() {
            let _ = fs::write(&ignore, "*\n");
        }
        if let Ok(dir) = fs::read_dir(root.join("tmp")) {
            for e in dir.flatten() {
                let old = e
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > STALE_TMP);
                if old {
                    let _ = fs::remove_file(e.path());
                }
            }
        }
        Ok(Self {
            root,
            limit,
            counter: AtomicU64::new(0),
            working: Mutex::default(),
        })
    }

    fn entry_path(&self, key: Fingerprint) -> PathBuf {
        let hex = format!("{:032x}", key.0);
        self.root.join("entries").join(&hex[..2]).join(format!("{hex}.entry"))
    }

    /// Every entry file: (path, size, last use).
    fn entry_files(&self) -> Vec<(PathBuf, u64, SystemTime)> {
        let mut out = Vec::new();
        let Ok(shards) = fs::read_dir(self.root.join("entries")) else {
            return out;
        };
        for shard in shards.flatten() {
            let Ok(files) = fs::read_dir(shard.path()) else {
                continue;
            };
            for f in files.flatten() {
                if let Ok(m) = f.metadata() {
                    out.push((f.path(), m.len(), m.modified().unwrap_or(SystemTime::UNIX_EPOCH)));
                }
            }
        }
        out
    }

    /// Counts entries and bytes, per kind.
    pub fn stats(&self) -> Stats {
        let mut s = Stats {
            limit: self.limit,
            ..Stats::default()
        };
        for (path, len, _) in self.entry_files() {
            match read_header(&path) {
                Ok(h) => {
                    s.entries += 1;
                    s.bytes += len;
                    let k = s.by_kind.entry(h.kind).or_default();
                    k.0 += 1;
                    k.1 += len;
                }
                Err(_) => s.unreadable += 1,
            }
        }
        s
    }

    /// Removes every entry and every temporary file (a writer that is still running loses
    /// that one entry); returns how many entries were removed.
    pub fn clear(&self) -> Result<usize, CacheError> {
        if let Ok(dir) = fs::read_dir(self.root.join("tmp")) {
            for e in dir.flatten() {
                let _ = fs::remove_file(e.path());
            }
        }
        let mut n = 0;
        for (path, _, _) in self.entry_files() {
            match fs::remove_file(&path) {
                Ok(()) => n += 1,
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(io_err(&path, e)),
            }
        }
        Ok(n)
    }

    /// Evicts least-recently-used entries until the total is within the limit, keeping the
    /// current evaluation's (a run whose own entries are larger than the limit leaves the
    /// directory above it until a later evaluation evicts them).
    fn evict(&self) {
        let mut files = self.entry_files();
        let mut total: u64 = files.iter().map(|f| f.1).sum();
        if total <= self.limit {
            return;
        }
        files.sort_by_key(|f| f.2);
        let working = self.working.lock().unwrap_or_else(|p| p.into_inner());
        for (path, len, _) in files {
            if total <= self.limit {
                break;
            }
            if !working.contains(&path) && fs::remove_file(&path).is_ok() {
                total -= len;
            }
        }
    }

    /// The bytes of the current evaluation's entries on disk.
    pub fn working_bytes(&self) -> u64 {
        let working = self.working.lock().unwrap_or_else(|p| p.into_inner());
        working
            .iter()
            .filter_map(|p| fs::metadata(p).ok())
            .map(|m| m.len())
            .sum()
    }

    /// Counts an entry in the current evaluation's working set.
    fn in_use(&self, path: &Path) {
        self.working
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(path.to_owned());
    }

    fn write_entry(&self, key: Fingerprint, kind: &str, outputs: &[Payload<'_>]) -> Result<PathBuf, CacheError> {
        // Header lengths do not depend on offsets, lengths or checksums (fixed width): a
        // header of zeros holds the place while the payloads stream, and the real one is
        // written over it once they are known.
        let header = |records: &[(u64, u64, u64)]| {
            let mut w = ByteWriter::new();
            w.u128(key.0).str(kind).u32(outputs.len() as u32);
            for (p, &(offset, len, sum)) in outputs.iter().zip(records) {
                w.str(&p.output.ty)
                    .u128(p.output.fingerprint.0)
                    .u64(offset)
                    .u64(len)
                    .u64(sum);
            }
            w.finish()
        };
        let probe = header(&vec![(0, 0, 0); outputs.len()]);
        let header_len = u32::try_from(probe.len())
            .ok()
            .filter(|&l| l <= MAX_HEADER)
            .ok_or_else(|| CacheError::HeaderTooLarge { kind: kind.to_owned() })?;

        let dest = self.entry_path(key);
        let dir = dest.parent().expect("entries have a shard directory");
        // Both made again if the cache folder was removed while this process had it open
        // (`rm -rf`, another process's `sample cache clear`).
        let tmp_dir = self.root.join("tmp");
        for d in [dir, &tmp_dir] {
            fs::create_dir_all(d).map_err(|e| io_err(d, e))?;
        }
        let nanos = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let tmp = tmp_dir.join(format!(
            "{:032x}.{}.{}.{nanos}.tmp",
            key.0,
            std::process::id(),
            self.counter.fetch_add(1, Ordering::Relaxed)
        ));
        let write = || -> io::Result<()> {
            let mut f = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
            f.write_all(MAGIC)?;
            f.write_all(&FORMAT.to_le_bytes())?;
            f.write_all(&header_len.to_le_bytes())?;
            f.write_all(&probe)?;
            f.write_all(&0u64.to_le_bytes())?;
            let mut records = Vec::with_capacity(outputs.len());
            let mut at = (PREFIX + probe.len() + 8) as u64;
            for p in outputs {
                let mut counted = Counted {
                    inner: &mut f,
                    len: 0,
                    hash: FingerprintHasher::default(),
                };
                (p.write)(&mut counted)?;
                let (len, sum) = (counted.len, counted.hash.finish());
                records.push((at, len, sum));
                at += len;
            }
            let header = header(&records);
            debug_assert_eq!(header.len(), probe.len());
            f.seek(SeekFrom::Start(PREFIX as u64))?;
            f.write_all(&header)?;
            f.write_all(&checksum(&header).to_le_bytes())?;
            let f = f.into_inner().map_err(|e| e.into_error())?;
            if f.metadata()?.len() != at {
                return Err(io::Error::other("the entry's length does not match its payloads"));
            }
            f.sync_all()?;
            drop(f);
            fs::rename(&tmp, &dest)?;
            // Make the rename itself durable.
            File::open(dir)?.sync_all()
        };
        write().map_err(|e| {
            let _ = fs::remove_file(&tmp);
            io_err(&dest, e)
        })?;
        Ok(dest)
    }
}

/// A sink that counts and hashes what passes through it: a payload's length and checksum as
/// it streams to the entry's file.
struct Counted<'a, W: Write> {
    inner: &'a mut W,
    len: u64,
    hash: FingerprintHasher,
}

impl<W: Write> Write for Counted<'_, W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.write(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Store for DiskCache {
    fn lookup(&self, key: Fingerprint) -> Option<Vec<StoredOutput>> {
        let path = self.entry_path(key);
        if !path.exists() {
            return None;
        }
        match read_header(&path) {
            Ok(h) if h.key == key => {
                self.in_use(&path);
                // Refresh the last-use time for eviction; failing to is harmless.
                if let Ok(f) = File::options().write(true).open(&path) {
                    let _ = f.set_modified(SystemTime::now());
                }
                Some(
                    h.outputs
                        .into_iter()
                        .map(|o| StoredOutput {
                            ty: o.ty,
                            fingerprint: o.fingerprint,
                        })
                        .collect(),
                )
            }
            _ => {
                self.forget(key);
                None
            }
        }
    }

    fn load(&self, key: Fingerprint, output: usize, decode: &mut Decode<'_>) -> Result<Value, StoreError> {
        Ok(self.load_output(key, output, decode)?)
    }

    fn save(&self, key: Fingerprint, kind: &str, outputs: &[Payload<'_>]) -> Result<(), StoreError> {
        // In the working set before it is renamed into place: another thread's eviction may
        // run in between, and would take a finished entry outside the set for an old one.
        self.in_use(&self.entry_path(key));
        self.write_entry(key, kind, outputs)?;
        self.evict();
        Ok(())
    }

    fn forget(&self, key: Fingerprint) {
        let _ = fs::remove_file(self.entry_path(key));
    }

    fn begin_evaluation(&self) {
        self.working.lock().unwrap_or_else(|p| p.into_inner()).clear();
    }

    fn end_evaluation(&self) -> Option<String> {
        let bytes = self.working_bytes();
        (bytes > self.limit).then(|| {
            let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
            format!(
                "cache {}: this run's entries take {:.1} MiB, more than the cache limit of {:.1} MiB; \
                 they are all kept (a run never evicts its own), so the directory stays above its limit \
                 until a later run evicts them; raise the limit with --cache-limit <MiB>",
                self.root.display(),
                mib(bytes),
                mib(self.limit),
            )
        })
    }
}

impl DiskCache {
    /// One output decoded as its bytes stream from the file (through a 1 MiB buffer), then
    /// checked against the payload's checksum, counted on the way (a value whose bytes fail it
    /// is dropped); the entry's key is checked first. `decode` must read every byte.
    fn load_output(&self, key: Fingerprint, output: usize, decode: &mut Decode<'_>) -> Result<Value, CacheError> {
        let path = self.entry_path(key);
        let corrupt = |why: &str| CacheError::Corrupt {
            path: path.clone(),
            why: why.to_owned(),
        };
        let h = read_header(&path)?;
        if h.key != key {
            return Err(corrupt("the entry's key does not match its name"));
        }
        let o = h.outputs.get(output).ok_or_else(|| corrupt("no such output"))?;
        let len = usize::try_from(o.len).map_err(|_| corrupt("payload too large"))?;
        let mut f = File::open(&path).map_err(|e| io_err(&path, e))?;
        f.seek(SeekFrom::Start(o.offset)).map_err(|e| io_err(&path, e))?;
        let mut payload = Hashed {
            inner: BufReader::with_capacity(1 << 20, f.take(o.len)),
            hash: FingerprintHasher::default(),
        };
        // A decoder reads every byte or fails, so the hash is the whole payload's.
        let value = decode(&mut ByteReader::stream(&mut payload, len)).map_err(|e| corrupt(&e.to_string()))?;
        if payload.hash.finish() != o.checksum {
            return Err(corrupt("payload checksum mismatch"));
        }
        Ok(value)
    }
}

/// A reader that hashes what passes through it: a payload's checksum as it streams in.
struct Hashed<R: Read> {
    inner: R,
    hash: FingerprintHasher,
}

impl<R: Read> Read for Hashed<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hash.write(&buf[..n]);
        Ok(n)
    }
}

#[cfg(test)]
mod tests;
