//! The disk cache against what goes wrong with files: truncation, flipped bytes, another
//! format version, a writer killed mid-write, concurrent writers, and the size bound.

use super::*;

fn out(ty: &str, fp: u128, bytes: &[u8]) -> (StoredOutput, Vec<u8>) {
    (
        StoredOutput {
            ty: ty.into(),
            fingerprint: Fingerprint(fp),
        },
        bytes.to_vec(),
    )
}

fn sample_entry() -> Vec<(StoredOutput, Vec<u8>)> {
    vec![out("Mesh", 11, b"first payload"), out("Moments", 22, &[7u8; 300])]
}

/// A payload's bytes as a value.
#[derive(Debug)]
struct Raw(Vec<u8>);

impl sample_engine::PortValue for Raw {
    fn fingerprint(&self) -> Fingerprint {
        sample_engine::fingerprint_of(&self.0)
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One payload's bytes, streamed back a byte at a time.
fn load_bytes(cache: &DiskCache, key: Fingerprint, output: usize) -> Result<Vec<u8>, StoreError> {
    let value = cache.load(key, output, &mut |r| {
        let mut bytes = Vec::new();
        while r.finish().is_err() {
            bytes.push(r.u8()?);
        }
        Ok(std::sync::Arc::new(Raw(bytes)))
    })?;
    Ok(sample_engine::downcast::<Raw>(&value).expect("a Raw").0.clone())
}

/// Reads everything back; `None` when the entry is a miss or any payload fails its check.
fn read_all(cache: &DiskCache, key: Fingerprint) -> Option<Vec<(StoredOutput, Vec<u8>)>> {
    let outs = cache.lookup(key)?;
    let mut all = Vec::new();
    for (i, o) in outs.into_iter().enumerate() {
        all.push((o, load_bytes(cache, key, i).ok()?));
    }
    Some(all)
}

#[test]
fn an_entry_round_trips_and_a_missing_one_is_a_miss() {
    let dir = tempfile::tempdir().unwrap();
    let cache = DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    let key = Fingerprint(0xabc);
    assert!(cache.lookup(key).is_none());
    cache.save_bytes(key, "load", &sample_entry()).unwrap();
    assert_eq!(read_all(&cache, key), Some(sample_entry()));
    let s = cache.stats();
    assert_eq!((s.entries, s.unreadable), (1, 0));
    assert_eq!(s.by_kind["load"].0, 1);
    // Reopening (a new process) finds it.
    let again = DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    assert_eq!(read_all(&again, key), Some(sample_entry()));
    assert_eq!(again.clear().unwrap(), 1);
    assert!(again.lookup(key).is_none());
    assert!(dir.path().join("CACHEDIR.TAG").exists());
}

/// The cache folder removed under an open cache (`rm -rf`, another process's `sample cache
/// clear`): the next entry is written all the same, and read back.
#[test]
fn an_entry_is_written_after_the_folder_was_removed() {
    let dir = tempfile::tempdir().unwrap();
    let cache = DiskCache::open(&dir.path().join("cache"), DEFAULT_LIMIT).unwrap();
    std::fs::remove_dir_all(dir.path().join("cache")).unwrap();
    let key = Fingerprint(0xdef);
    cache.save_bytes(key, "kind", &sample_entry()).unwrap();
    assert_eq!(read_all(&cache, key), Some(sample_entry()));
}

#[test]
fn every_truncation_and_every_flipped_byte_is_a_miss_never_a_wrong_value() {
    let dir = tempfile::tempdir().unwrap();
    let cache = DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    let key = Fingerprint(0x1234_5678);
    cache.save_bytes(key, "zernike", &sample_entry()).unwrap();
    let path = cache.entry_path(key);
    let good = fs::read(&path).unwrap();
    for cut in 0..good.len() {
        fs::write(&path, &good[..cut]).unwrap();
        assert_eq!(read_all(&cache, key), None, "truncated to {cut} bytes");
    }
    for at in 0..good.len() {
        let mut bad = good.clone();
        bad[at] ^= 0x10;
        fs::write(&path, &bad).unwrap();
        let got = read_all(&cache, key);
        assert!(
            got.is_none() || got == Some(sample_entry()),
            "a flipped byte at {at} read as a different value"
        );
        assert!(got.is_none(), "a flipped byte at {at} went unnoticed");
    }
    // Another format version.
    let mut foreign = good.clone();
    foreign[8..12].copy_from_slice(&(FORMAT + 1).to_le_bytes());
    fs::write(&path, &foreign).unwrap();
    assert!(cache.lookup(key).is_none());
    assert!(!path.exists(), "an unusable entry is removed");
    // An entry under another key's name.
    cache.save_bytes(key, "zernike", &sample_entry()).unwrap();
    let other = Fingerprint(0x9999);
    let other_path = cache.entry_path(other);
    fs::create_dir_all(other_path.parent().unwrap()).unwrap();
    fs::copy(&path, &other_path).unwrap();
    assert!(cache.lookup(other).is_none());
    assert_eq!(read_all(&cache, key), Some(sample_entry()));
}

#[test]
fn a_writer_killed_mid_write_leaves_nothing_that_reads_as_valid() {
    let dir = tempfile::tempdir().unwrap();
    let cache = DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    let key = Fingerprint(77);
    // What a kill -9 leaves: a partial temporary file, never renamed.
    cache.save_bytes(key, "blur", &sample_entry()).unwrap();
    let full = fs::read(cache.entry_path(key)).unwrap();
    cache.forget(key);
    let tmp = cache.root.join("tmp").join(format!("{:032x}.1.0.0.tmp", key.0));
    fs::write(&tmp, &full[..full.len() / 2]).unwrap();
    assert!(cache.lookup(key).is_none());
    assert_eq!(cache.stats().entries, 0);
    // Old leftovers are cleaned when a process opens the cache.
    let f = File::options().write(true).open(&tmp).unwrap();
    f.set_modified(SystemTime::now() - 2 * STALE_TMP).unwrap();
    drop(f);
    DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    assert!(!tmp.exists());
}

#[test]
fn concurrent_writers_and_readers_of_one_directory_never_corrupt_it() {
    let dir = tempfile::tempdir().unwrap();
    std::thread::scope(|s| {
        for t in 0..4u128 {
            let path = dir.path().to_owned();
            s.spawn(move || {
                // Each thread has its own handle, as separate processes would.
                let cache = DiskCache::open(&path, DEFAULT_LIMIT).unwrap();
                for i in 0..40u128 {
                    // Keys 0..20 are written by every thread; the rest by one.
                    let key = Fingerprint(if i < 20 { i } else { 1000 * (t + 1) + i });
                    let payload = vec![(key.0 % 251) as u8; 1000 + key.0 as usize % 5000];
                    cache.save_bytes(key, "k", &[out("T", key.0, &payload)]).unwrap();
                    if let Some(got) = read_all(&cache, Fingerprint(i / 2)) {
                        let k = i / 2;
                        assert_eq!(got[0].1, vec![(k % 251) as u8; 1000 + k as usize % 5000]);
                    }
                }
            });
        }
    });
    let cache = DiskCache::open(dir.path(), DEFAULT_LIMIT).unwrap();
    let s = cache.stats();
    assert_eq!((s.entries, s.unreadable), (20 + 4 * 20, 0));
    assert_eq!(fs::read_dir(cache.root.join("tmp")).unwrap().count(), 0);
}

#[test]
fn the_size_bound_evicts_the_least_recently_used() {
    let dir = tempfile::tempdir().unwrap();
    let payload = vec![0u8; 10_000];
    let entry_size = {
        let probe = DiskCache::open(&dir.path().join("probe"), DEFAULT_LIMIT).unwrap();
        probe.save_bytes(Fingerprint(0), "k", &[out("T", 0, &payload)]).unwrap();
        probe.stats().bytes
    };
    let cache = DiskCache::open(dir.path(), 3 * entry_size).unwrap();
    let age = |key: u128, secs: u64| {
        let f = File::options()
            .write(true)
            .open(cache.entry_path(Fingerprint(key)))
            .unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(secs)).unwrap();
    };
    for k in 1..=3 {
        cache.save_bytes(Fingerprint(k), "k", &[out("T", k, &payload)]).unwrap();
    }
    age(1, 300);
    age(2, 200);
    age(3, 100);
    // In a later evaluation, using 1 makes it the most recent; adding a fourth then evicts
    // 2, the least recent.
    cache.begin_evaluation();
    assert!(cache.lookup(Fingerprint(1)).is_some());
    cache.save_bytes(Fingerprint(4), "k", &[out("T", 4, &payload)]).unwrap();
    let present: Vec<u128> = (1..=4).filter(|&k| cache.lookup(Fingerprint(k)).is_some()).collect();
    assert_eq!(present, [1, 3, 4]);
    assert!(cache.stats().bytes <= 3 * entry_size);
}

/// An evaluation's own entries (saved, or looked up) are never evicted while it runs, even
/// when together they are over the limit: a large mesh's run would otherwise evict its first
/// results as it writes its last, and recompute them on every warm run. The next evaluation
/// evicts them as usual.
#[test]
fn an_evaluation_never_evicts_its_own_entries() {
    let dir = tempfile::tempdir().unwrap();
    let payload = vec![0u8; 10_000];
    let cache = DiskCache::open(dir.path(), 15_000).unwrap();
    cache.begin_evaluation();
    for k in 1..=3 {
        cache.save_bytes(Fingerprint(k), "k", &[out("T", k, &payload)]).unwrap();
    }
    let present = |keys: std::ops::RangeInclusive<u128>| -> Vec<u128> {
        keys.filter(|&k| cache.entry_path(Fingerprint(k)).exists()).collect()
    };
    assert_eq!(present(1..=3), [1, 2, 3]);
    assert!(cache.stats().bytes > cache.stats().limit);
    // The run is told that its own entries are over the limit, and how to raise it.
    let note = cache.end_evaluation().expect("a note: 30 kB of entries, a 15 kB limit");
    assert!(
        note.contains("--cache-limit") && note.contains("more than the cache limit"),
        "{note}"
    );
    // The next evaluation reads 3 and writes 4: the others go.
    cache.begin_evaluation();
    assert!(cache.lookup(Fingerprint(3)).is_some());
    cache.save_bytes(Fingerprint(4), "k", &[out("T", 4, &payload)]).unwrap();
    assert_eq!(present(1..=4), [3, 4]);
    // One entry read: within the limit, nothing to say.
    cache.begin_evaluation();
    assert!(cache.lookup(Fingerprint(4)).is_some());
    assert_eq!(cache.end_evaluation(), None);
}

#[test]
fn folders_of_other_format_versions_are_removed_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("v1");
    std::fs::create_dir_all(old.join("entries")).unwrap();
    std::fs::write(old.join("entries").join("stale"), [0u8; 64]).unwrap();
    // Not cache folders: kept.
    std::fs::create_dir_all(dir.path().join("v7-notes")).unwrap();
    std::fs::create_dir_all(dir.path().join("v3")).unwrap();
    let _cache = DiskCache::open(dir.path(), 1 << 20).unwrap();
    assert!(!old.exists(), "format 1's entries are unreadable now");
    assert!(dir.path().join("v7-notes").exists());
    assert!(dir.path().join("v3").exists(), "no `entries/`: not ours");
    assert!(dir.path().join(format!("v{FORMAT}")).join("entries").is_dir());
}

#[test]
fn an_unreadable_entry_is_a_corrupt_error_naming_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("entry");
    std::fs::write(&path, b"SMPLCACH").unwrap();
    match read_header(&path) {
        Err(CacheError::Corrupt { path: p, why }) => {
            assert_eq!(p, path);
            assert_eq!(why, "shorter than an entry's prefix");
        }
        other => panic!("{:?}", other.err()),
    }
    let missing = dir.path().join("gone");
    assert!(matches!(read_header(&missing), Err(CacheError::Io { path, .. }) if path == missing));
}
