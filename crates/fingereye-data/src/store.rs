//! A filesystem zarr store whose writes are atomic (write temp + fsync + rename), and small file helpers.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use zarrs::filesystem::{FilesystemStore, FilesystemStoreCreateError};
use zarrs::storage::byte_range::ByteRangeIterator;
use zarrs::storage::{
    store_set_partial_many, Bytes, MaybeBytesIterator, OffsetBytesIterator, ReadableStorageTraits,
    StorageError, StoreKey, StorePrefix, WritableStorageTraits,
};

/// Suffix of in-flight temporary files (left behind only by a crash; removed on open).
pub(crate) const TMP_SUFFIX: &str = ".tmp";

/// [`FilesystemStore`] whose `set` never leaves a half-written value: it writes a temporary file and
/// renames it over the key, so a killed process leaves either the old or the new file. Replacing an
/// existing file fsyncs the temporary first (committed data is never at risk); new files are fsynced in
/// one batch by [`AtomicStore::sync_pending`] at commit.
#[derive(Debug)]
pub(crate) struct AtomicStore {
    inner: FilesystemStore,
    pending: Mutex<Vec<PathBuf>>,
}

impl AtomicStore {
    pub(crate) fn new(path: &Path) -> Result<Self, FilesystemStoreCreateError> {
        FilesystemStore::new(path).map(|inner| Self {
            inner,
            pending: Mutex::new(Vec::new()),
        })
    }

    /// Fsyncs every file created since the last call, and their directories.
    pub(crate) fn sync_pending(&self) -> std::io::Result<()> {
        let paths = std::mem::take(&mut *self.pending.lock().unwrap_or_else(|e| e.into_inner()));
        let mut dirs: Vec<PathBuf> = Vec::new();
        for p in &paths {
            match std::fs::File::open(p) {
                Ok(f) => f.sync_all()?,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => return Err(e),
            }
            let mut d = p.parent();
            while let Some(dir) = d {
                if dir == self.inner.key_to_fspath(&StoreKey::root())
                    || dirs.iter().any(|x| x == dir)
                {
                    break;
                }
                dirs.push(dir.to_path_buf());
                d = dir.parent();
            }
        }
        dirs.push(self.inner.key_to_fspath(&StoreKey::root()));
        for d in dirs {
            if let Ok(f) = std::fs::File::open(&d) {
                f.sync_all()?;
            }
        }
        Ok(())
    }
}

impl ReadableStorageTraits for AtomicStore {
    fn get_partial_many<'a>(
        &'a self,
        key: &StoreKey,
        byte_ranges: ByteRangeIterator<'a>,
    ) -> Result<MaybeBytesIterator<'a>, StorageError> {
        self.inner.get_partial_many(key, byte_ranges)
    }
    fn size_key(&self, key: &StoreKey) -> Result<Option<u64>, StorageError> {
        self.inner.size_key(key)
    }
    fn supports_get_partial(&self) -> bool {
        self.inner.supports_get_partial()
    }
}

impl WritableStorageTraits for AtomicStore {
    fn set(&self, key: &StoreKey, value: Bytes) -> Result<(), StorageError> {
        let path = self.inner.key_to_fspath(key);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        let existed = path.exists();
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(TMP_SUFFIX);
        let tmp = PathBuf::from(tmp);
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&value)?;
            if existed {
                f.sync_all()?;
            }
        }
        std::fs::rename(&tmp, &path)?;
        if !existed {
            self.pending
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(path);
        }
        Ok(())
    }
    fn set_partial_many(
        &self,
        key: &StoreKey,
        offset_values: OffsetBytesIterator,
    ) -> Result<(), StorageError> {
        store_set_partial_many(self, key, offset_values)
    }
    fn erase(&self, key: &StoreKey) -> Result<(), StorageError> {
        self.inner.erase(key)
    }
    fn erase_prefix(&self, prefix: &StorePrefix) -> Result<(), StorageError> {
        self.inner.erase_prefix(prefix)
    }
    fn supports_set_partial(&self) -> bool {
        false
    }
}

/// Writes `bytes` to `path` atomically and durably: temp file, fsync, rename, fsync of the directory.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(TMP_SUFFIX);
    let tmp = PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    if let Some(dir) = path.parent() {
        std::fs::File::open(dir)?.sync_all()?;
    }
    Ok(())
}
