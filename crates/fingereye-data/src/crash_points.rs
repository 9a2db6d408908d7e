//! Named moments inside [`EpisodeWriter::commit`](crate::EpisodeWriter::commit) at which a crash test
//! can stop the process, so that a kill lands inside a commit deterministically rather than by timing.
//!
//! Nothing is installed in normal use: each moment costs one check of an unset `OnceLock`. A test
//! recorder installs a hook (for example one that sends SIGKILL to its own process) and the commit calls
//! it at every [`CommitStage`] it passes.

use std::sync::OnceLock;

/// A moment inside a commit, in the order the commit passes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommitStage {
    /// Every open chunk is flushed; no stored shape has changed yet.
    ChunksFlushed,
    /// The shape of the stored array with this index (in [`Dataset::array_keys`](crate::Dataset::array_keys)
    /// order) has been stored; the arrays after it still have the committed length.
    ShapeStored(usize),
    /// Every shape is stored and synced; `meta/fingereye/commit.json` is still the old one.
    ShapesSynced,
    /// `meta/fingereye/commit.json` lists the new episode (the commit point); `meta/episode_ends` does not yet.
    CommitPointWritten,
    /// `meta/episode_ends` lists the new episode; the write-ahead log is still on disk.
    EndsWritten,
    /// The write-ahead log is removed; the open-episode marker is still on disk.
    LogRemoved,
}

/// The hook a commit calls at every stage.
pub type CommitHook = fn(CommitStage);

static HOOK: OnceLock<CommitHook> = OnceLock::new();

/// Installs `hook` for the rest of the process; false if one was installed already (it stays).
pub fn install(hook: CommitHook) -> bool {
    HOOK.set(hook).is_ok()
}

/// Calls the installed hook, if any.
pub(crate) fn reached(stage: CommitStage) {
    if let Some(hook) = HOOK.get() {
        hook(stage);
    }
}
