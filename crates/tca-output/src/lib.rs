//! The one way every tca command writes a file (README, "Output files"):
//!
//! - A file is written under `.NAME.partial-PID` in the folder of `NAME` and
//!   appears under `NAME` only once complete (synced, then renamed).
//! - An existing `NAME` is refused unless `--force`, and then replaced only
//!   by a complete file; a failure or kill leaves it untouched. A killed
//!   run leaves its partial file (a recording there is readable by
//!   `tca recover`).
//! - Symlinks: the link is a name like any other. It counts as existing
//!   (dangling or not), and `--force` replaces the link itself by the new
//!   file; its target is never opened or written. A name that resolves to
//!   a device, pipe or socket (`/dev/null`, `/dev/stdout`) is written in
//!   place instead, since it cannot be replaced.
//! - Writers of one name take an exclusive lock on `.NAME.lock` for the
//!   whole write (the file names the holder's PID for the second writer's
//!   message), so of two writers at once the second fails at start;
//!   without `--force` the final rename never replaces a file that
//!   appeared meanwhile (a hard link, which fails if the name exists).
//! - The files of one analysis (or sweep) in a folder form a set, listed in
//!   `.tca-KIND.outputs`: a new set is written in a staging folder and moved
//!   in whole, and files of the old set that the new one lacks are removed.
//!   A staging folder a killed writer left is removed by the next writer.
//!   A set may hold folders of files too (listed as `NAME/`): each is moved
//!   in whole, replaces the old set's folder of that name under `force`, and
//!   an old set's folder the new one lacks is removed with its files.

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

use std::collections::BTreeSet;
use std::fs::{self, File, OpenOptions, TryLockError};
use std::io::{self, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Why an output cannot be written. Every message is one line and names
/// the file.
#[derive(Debug)]
pub enum OutputError {
    /// The caller asked for something refused by the rules above (a name
    /// that exists without `force`, a folder where a file is wanted): a
    /// usage error.
    Refused(String),
    /// The system failed while writing.
    Io {
        /// What was being done and to which path, e.g. `cannot write out.csv`.
        context: String,
        /// The system's reason.
        source: io::Error,
    },
    /// Any other failure while writing (a busy lock, a name that appeared
    /// meanwhile).
    Failed(String),
}

impl OutputError {
    /// Whether the caller's request was refused (as opposed to a failure
    /// while working).
    pub fn is_refusal(&self) -> bool {
        matches!(self, Self::Refused(_))
    }
}

impl std::fmt::Display for OutputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Refused(m) | Self::Failed(m) => f.write_str(m),
            Self::Io { context, source } => write!(f, "{context}: {source}"),
        }
    }
}

impl std::error::Error for OutputError {}

impl From<OutputError> for io::Error {
    fn from(e: OutputError) -> Self {
        match e {
            // The kind survives for callers that match on it; the context is
            // added again by whoever reports the error with its path.
            OutputError::Io { source, .. } => source,
            other => io::Error::other(other.to_string()),
        }
    }
}

/// The result of an output operation.
pub type Result<T = (), E = OutputError> = std::result::Result<T, E>;

/// A one-line error about `path`, with the system's reason once.
pub fn io_error(what: &str, path: &Path, e: &io::Error) -> OutputError {
    OutputError::Io {
        context: format!("{what} {}", path.display()),
        source: io::Error::new(e.kind(), e.to_string()),
    }
}

fn refused(msg: impl Into<String>) -> OutputError {
    OutputError::Refused(msg.into())
}

/// Refuses `path` if it exists (a symlink counts, dangling or not) and
/// `force` is off.
pub fn check_new(path: &Path, force: bool) -> Result {
    if !force && fs::symlink_metadata(path).is_ok() {
        return Err(refused(format!(
            "{} already exists; pass --force to replace it",
            path.display()
        )));
    }
    Ok(())
}

/// Whether `path` resolves to something that is neither a regular file
/// nor a folder (a device such as `/dev/null`, a pipe): such a target is
/// written in place, since renaming a file over it would replace it.
pub fn is_special(path: &Path) -> bool {
    fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// The folder and file name of an output, the folder checked to exist.
fn split(path: &Path) -> Result<(PathBuf, String)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| refused(format!("{}: not a file name", path.display())))?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    match fs::metadata(&parent) {
        Ok(m) if m.is_dir() => Ok((parent, name)),
        Ok(_) => Err(OutputError::Failed(format!(
            "cannot write {}: {} is not a folder",
            path.display(),
            parent.display()
        ))),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(OutputError::Failed(format!(
            "cannot write {}: folder {} does not exist",
            path.display(),
            parent.display()
        ))),
        Err(e) => Err(io_error("cannot write", path, &e)),
    }
}

/// Refuses a pipe nobody reads: opening it to write would wait forever.
/// A non-blocking open fails at once then (and succeeds if a reader is
/// there, which the blocking open after it then finds).
fn no_reader_refused(path: &Path) -> Result {
    use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
    if !fs::metadata(path).is_ok_and(|m| m.file_type().is_fifo()) {
        return Ok(());
    }
    match OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
    {
        Ok(_) => Ok(()),
        Err(e) if e.raw_os_error() == Some(libc::ENXIO) => Err(OutputError::Failed(format!(
            "cannot write {}: a pipe with no reader",
            path.display()
        ))),
        Err(e) => Err(io_error("cannot open", path, &e)),
    }
}

/// `.NAME.TAG` beside `path`.
pub fn sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{tag}"))
}

/// Where process `pid` writes `path` before it is complete:
/// `.NAME.partial-PID` in the same folder.
pub fn partial_path(path: &Path, pid: u32) -> PathBuf {
    sibling(path, &format!("partial-{pid}"))
}

/// Whether process `pid` is alive (on systems without `/proc`, always).
pub fn pid_alive(pid: u32) -> bool {
    !Path::new("/proc/self").exists() || Path::new(&format!("/proc/{pid}")).exists()
}

/// An exclusive lock on `.NAME.lock`, removed when released.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    _file: File,
}

impl Lock {
    /// Takes the lock of `path`, or fails at once if another process holds it.
    pub fn take(path: &Path) -> Result<Self> {
        Self::take_shown(path, path)
    }

    /// Takes the lock of `path`; a busy lock's message names `shown` as
    /// what is being written (a set's folder rather than its key).
    fn take_shown(path: &Path, shown: &Path) -> Result<Self> {
        let lock = sibling(path, "lock");
        let busy = || OutputError::Failed(busy_message(shown, &lock));
        // A holder that just finished removes the file: a lock taken on
        // the removed file would guard nothing, so open the name again.
        for _ in 0..16 {
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&lock)
                .map_err(|e| io_error("cannot create", &lock, &e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => return Err(busy()),
                Err(TryLockError::Error(e)) => return Err(io_error("cannot lock", &lock, &e)),
            }
            let held = file
                .metadata()
                .map_err(|e| io_error("cannot lock", &lock, &e))?;
            if fs::metadata(&lock).is_ok_and(|m| m.dev() == held.dev() && m.ino() == held.ino()) {
                // Who holds it, for the message a second writer gets; the
                // lock itself is the system's, so a holder that dies
                // releases it whatever the file says.
                let mut file = file;
                let _ = file
                    .set_len(0)
                    .and_then(|()| writeln!(file, "{}", std::process::id()));
                return Ok(Self {
                    path: lock,
                    _file: file,
                });
            }
        }
        Err(busy())
    }
}

/// Why a lock is busy: the process that holds it, as its file names it,
/// and what to do.
fn busy_message(shown: &Path, lock: &Path) -> String {
    let holder = fs::read_to_string(lock)
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok());
    match holder {
        Some(pid) if pid_alive(pid) => format!(
            "{} is being written by another tca process (process {pid} holds {}); try again when it ends",
            shown.display(),
            lock.display()
        ),
        Some(pid) => format!(
            "{} is being written by another tca process (process {pid}, not running on this machine, holds {}: another machine sharing the folder); try again when it ends",
            shown.display(),
            lock.display()
        ),
        None => format!(
            "{} is being written by another tca process (it holds {}); try again when it ends",
            shown.display(),
            lock.display()
        ),
    }
}

/// Removes what writers of the set `key` that are gone left beside it:
/// their staging folders `.tca-KIND.partial-PID`. Called under the set's
/// lock, which no other writer holds, so none of them is in use (the
/// process check guards a file system without locks); they hold nothing
/// worth keeping, as a set is staged only once all its work is done.
fn remove_dead_stages(dir: &Path, key: &Path) {
    let Some(name) = key.file_name() else {
        return;
    };
    for (entry, pid) in partials(dir, name) {
        let dead = pid == std::process::id() || !pid_alive(pid);
        if dead && entry.file_type().is_ok_and(|t| t.is_dir()) {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
}

/// The entries `.NAME.partial-PID` in `dir` that writers of `name` left
/// (staging folders, unfinished files), with the process id each names.
pub fn partials(dir: &Path, name: &std::ffi::OsStr) -> Vec<(fs::DirEntry, u32)> {
    let prefix = format!(".{}.partial-", name.to_string_lossy());
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| {
            let file = entry.file_name();
            let pid = file.to_string_lossy().strip_prefix(&prefix)?.parse().ok()?;
            Some((entry, pid))
        })
        .collect()
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Removed while still held (the file closes after this), so a
        // waiting writer either sees the lock held or the name gone.
        let _ = fs::remove_file(&self.path);
    }
}

/// Renames `from` to `to` unless `to` exists: a hard link fails if the
/// name is taken, so of two writers only one can succeed.
fn rename_noreplace(from: &Path, to: &Path) -> io::Result<()> {
    match fs::hard_link(from, to) {
        Ok(()) => fs::remove_file(from),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Err(e),
        // A file system without hard links: the lock still keeps tca's
        // own writers apart.
        Err(_) if fs::symlink_metadata(to).is_err() => fs::rename(from, to),
        Err(e) => Err(e),
    }
}

/// Flushes a folder's entries (the rename) to disk, where the system allows.
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// One output file being written under its partial name.
#[derive(Debug)]
pub struct Output {
    path: PathBuf,
    /// The partial file; `None` when a device is written in place.
    tmp: Option<PathBuf>,
    force: bool,
    done: bool,
    lock: Option<Lock>,
}

impl Output {
    /// Claims `path` and opens its partial file (or the device it names).
    pub fn create(path: &Path, force: bool) -> Result<(Self, File)> {
        check_new(path, force)?;
        if is_special(path) {
            no_reader_refused(path)?;
            let file = OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(|e| io_error("cannot open", path, &e))?;
            let out = Self {
                path: path.to_path_buf(),
                tmp: None,
                force,
                done: false,
                lock: None,
            };
            return Ok((out, file));
        }
        if fs::metadata(path).is_ok_and(|m| m.is_dir()) {
            return Err(refused(format!(
                "{} is a folder; name a file to write",
                path.display()
            )));
        }
        split(path)?;
        let lock = Lock::take(path)?;
        // Another writer may have finished between the check and the lock.
        check_new(path, force)?;
        let tmp = partial_path(path, std::process::id());
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| {
                if e.kind() == io::ErrorKind::AlreadyExists {
                    OutputError::Failed(format!(
                        "{} exists (left by an earlier run); recover or remove it",
                        tmp.display()
                    ))
                } else {
                    io_error("cannot create", path, &e)
                }
            })?;
        let out = Self {
            path: path.to_path_buf(),
            tmp: Some(tmp),
            force,
            done: false,
            lock: Some(lock),
        };
        Ok((out, file))
    }

    /// Where the bytes go until the commit.
    pub fn partial(&self) -> &Path {
        self.tmp.as_deref().unwrap_or(&self.path)
    }

    /// Moves the complete (already synced) file to its final name.
    pub fn commit(mut self) -> Result {
        let Some(tmp) = self.tmp.clone() else {
            self.done = true;
            return Ok(());
        };
        let moved = if self.force {
            fs::rename(&tmp, &self.path)
        } else {
            rename_noreplace(&tmp, &self.path)
        };
        match moved {
            Ok(()) => {
                self.done = true;
                sync_dir(&split(&self.path)?.0);
                Ok(())
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                // Keep the work: it is complete, only its name is taken.
                self.done = true;
                Err(OutputError::Failed(format!(
                    "{} appeared while this run was writing; the new file is kept as {}",
                    self.path.display(),
                    tmp.display()
                )))
            }
            Err(e) => Err(io_error("cannot write", &self.path, &e)),
        }
    }

    /// For a finished but incomplete file (an interrupted run): moves it
    /// to its final name only if that name is free, else leaves it under
    /// its partial name and the old file untouched. Returns where it is.
    pub fn commit_if_free(mut self) -> PathBuf {
        self.done = true;
        let Some(tmp) = self.tmp.clone() else {
            return self.path.clone();
        };
        if fs::symlink_metadata(&self.path).is_err() && rename_noreplace(&tmp, &self.path).is_ok() {
            return self.path.clone();
        }
        tmp
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        // Not committed: a failure. Nothing of it is worth keeping.
        if !self.done
            && let Some(tmp) = &self.tmp
        {
            let _ = fs::remove_file(tmp);
        }
        drop(self.lock.take());
    }
}

/// Writes a whole file by the rules above.
pub fn write_file(path: &Path, bytes: &[u8], force: bool) -> Result {
    let (out, file) = Output::create(path, force)?;
    out.write_and_commit(file, bytes)
}

impl Output {
    /// Writes `bytes` into the file [`Output::create`] opened, then commits.
    pub fn write_and_commit(self, mut file: File, bytes: &[u8]) -> Result {
        let path = self.path.clone();
        file.write_all(bytes)
            .and_then(|()| file.flush())
            .map_err(|e| io_error("cannot write", &path, &e))?;
        if self.tmp.is_some() {
            file.sync_all()
                .map_err(|e| io_error("cannot write", &path, &e))?;
        }
        drop(file);
        self.commit()
    }
}

/// A file written through a buffer by the rules above, for writers that
/// produce it piece by piece; it appears under its name on
/// [`commit`](Self::commit), and a writer dropped uncommitted leaves
/// nothing behind.
#[derive(Debug)]
pub struct Writer {
    out: Option<Output>,
    file: Option<io::BufWriter<File>>,
}

impl Writer {
    /// Claims `path` (see [`Output::create`]) and buffers what is written to it.
    pub fn create(path: &Path, force: bool) -> Result<Self> {
        let (out, file) = Output::create(path, force)?;
        Ok(Self {
            out: Some(out),
            file: Some(io::BufWriter::with_capacity(1 << 16, file)),
        })
    }

    /// Flushes, syncs and moves the file to its final name.
    pub fn commit(mut self) -> Result {
        let (Some(out), Some(file)) = (self.out.take(), self.file.take()) else {
            unreachable!("a writer is committed once, by value")
        };
        let path = out.path.clone();
        let file = file
            .into_inner()
            .map_err(|e| io_error("cannot write", &path, e.error()))?;
        if out.tmp.is_some() {
            file.sync_all()
                .map_err(|e| io_error("cannot write", &path, &e))?;
        }
        drop(file);
        out.commit()
    }

    fn buffer(&mut self) -> &mut io::BufWriter<File> {
        self.file.as_mut().expect("not yet committed")
    }
}

impl Write for Writer {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.buffer().write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.buffer().write_all(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.buffer().flush()
    }
}

/// The outputs of one command in one folder, replaced as a set.
#[derive(Debug)]
pub struct OutputSet {
    dir: PathBuf,
    stage: PathBuf,
    manifest: PathBuf,
    force: bool,
    done: bool,
    lock: Option<Lock>,
    /// Whether `begin` made the folder (removed again if nothing lands in it).
    created: bool,
}

impl OutputSet {
    /// Starts a set of `kind` (`analyse`, `sweep`) in `dir`. Without
    /// `force`, refuses a folder holding an earlier set, or any of the
    /// `always` files every set has.
    pub fn begin(dir: &Path, force: bool, kind: &str, always: &[&str]) -> Result<Self> {
        // An output of the wrong kind is bad usage, as a folder named
        // where a file is wanted is in `Output::create`.
        if fs::metadata(dir).is_ok_and(|m| !m.is_dir()) {
            return Err(refused(format!(
                "{} is not a folder; name a folder to write the outputs into",
                dir.display()
            )));
        }
        let created = fs::symlink_metadata(dir).is_err();
        fs::create_dir_all(dir).map_err(|e| io_error("cannot create folder", dir, &e))?;
        let key = dir.join(format!("tca-{kind}"));
        let lock = Lock::take_shown(&key, dir)?;
        // A killed run's staging folder is never its own again (a new
        // run has a new PID): without this it would stay for good.
        remove_dead_stages(dir, &key);
        let manifest = sibling(&key, "outputs");
        if !force {
            let mut old: BTreeSet<String> = read_manifest(&manifest);
            old.extend(read_manifest_dirs(&manifest));
            old.extend(always.iter().map(|s| s.to_string()));
            let present: Vec<String> = old
                .into_iter()
                .filter(|n| fs::symlink_metadata(dir.join(n)).is_ok())
                .collect();
            if !present.is_empty() {
                return Err(refused(format!(
                    "{} already holds the outputs of an earlier tca {kind} ({}); pass --force to replace them",
                    dir.display(),
                    present.join(", ")
                )));
            }
        }
        let stage = partial_path(&key, std::process::id());
        fs::create_dir(&stage).map_err(|e| io_error("cannot create folder", &stage, &e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            stage,
            manifest,
            force,
            done: false,
            lock: Some(lock),
            created,
        })
    }

    /// The folder the set is written into before the commit.
    pub fn stage(&self) -> &Path {
        &self.stage
    }

    /// Moves the set into its folder, removes the old set's other files
    /// and records the new list.
    pub fn commit(mut self) -> Result {
        let read = |e: io::Error| io_error("cannot read", &self.stage, &e);
        let mut names = Vec::new();
        for entry in fs::read_dir(&self.stage).map_err(read)? {
            let entry = entry.map_err(read)?;
            names.push(entry.file_name().to_string_lossy().into_owned());
        }
        names.sort();
        if !self.force
            && let Some(n) = names
                .iter()
                .find(|n| fs::symlink_metadata(self.dir.join(n)).is_ok())
        {
            return Err(refused(format!(
                "{} appeared while this command ran; pass --force to replace it",
                self.dir.join(n).display()
            )));
        }
        let old = read_manifest(&self.manifest);
        let old_dirs = read_manifest_dirs(&self.manifest);
        let mut dirs = BTreeSet::new();
        for n in &names {
            let (from, to) = (self.stage.join(n), self.dir.join(n));
            let is_dir = fs::symlink_metadata(&from).is_ok_and(|m| m.is_dir());
            let moved = if is_dir {
                dirs.insert(n.clone());
                move_dir(&from, &to, self.force)
            } else if self.force {
                fs::rename(&from, &to)
            } else {
                rename_noreplace(&from, &to)
            };
            moved.map_err(|e| io_error("cannot write", &to, &e))?;
        }
        for stale in old.iter().filter(|o| !names.contains(o)) {
            let p = self.dir.join(stale);
            if fs::symlink_metadata(&p).is_ok_and(|m| !m.is_dir()) {
                fs::remove_file(&p).map_err(|e| io_error("cannot remove", &p, &e))?;
            }
        }
        // Only folders the old set listed as its own, and only real ones.
        for stale in old_dirs.iter().filter(|o| !names.contains(o)) {
            let p = self.dir.join(stale);
            if fs::symlink_metadata(&p).is_ok_and(|m| m.is_dir()) {
                fs::remove_dir_all(&p).map_err(|e| io_error("cannot remove", &p, &e))?;
            }
        }
        let listed: Vec<String> = names
            .iter()
            .map(|n| {
                if dirs.contains(n) {
                    format!("{n}/")
                } else {
                    n.clone()
                }
            })
            .collect();
        let mut list = listed.join("\n");
        list.push('\n');
        let tmp = sibling(&self.manifest, "new");
        fs::write(&tmp, list)
            .and_then(|()| fs::rename(&tmp, &self.manifest))
            .map_err(|e| io_error("cannot write", &self.manifest, &e))?;
        self.done = true;
        let _ = fs::remove_dir_all(&self.stage);
        sync_dir(&self.dir);
        Ok(())
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if !self.done {
            let _ = fs::remove_dir_all(&self.stage);
        }
        drop(self.lock.take());
        if !self.done && self.created {
            // Only if empty: a failed first analysis leaves no folder behind.
            let _ = fs::remove_dir(&self.dir);
        }
    }
}

/// The file names a set's list holds (only plain names: a list edited to
/// name `../x` removes nothing outside the folder).
fn read_manifest(path: &Path) -> BTreeSet<String> {
    fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter(|l| plain(l))
        .map(str::to_string)
        .collect()
}

/// The folder names a set's list holds (`NAME/`, NAME plain).
fn read_manifest_dirs(path: &Path) -> BTreeSet<String> {
    fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.strip_suffix('/').filter(|n| plain(n)))
        .map(str::to_string)
        .collect()
}

/// A name inside the folder itself.
fn plain(name: &str) -> bool {
    !name.is_empty() && !name.contains('/') && name != "." && name != ".."
}

/// Moves the staged folder `from` to `to`. Under `force` an existing `to`
/// is first moved aside (beside it, as `.NAME.replaced`) and removed once
/// the new folder is in place; without it an existing `to` is refused.
fn move_dir(from: &Path, to: &Path, force: bool) -> io::Result<()> {
    if fs::symlink_metadata(to).is_err() {
        return fs::rename(from, to);
    }
    if !force {
        return Err(io::Error::new(
            io::ErrorKind::AlreadyExists,
            "it appeared while this command ran",
        ));
    }
    let aside = sibling(to, "replaced");
    if fs::symlink_metadata(&aside).is_ok_and(|m| m.is_dir()) {
        fs::remove_dir_all(&aside)?;
    } else if fs::symlink_metadata(&aside).is_ok() {
        fs::remove_file(&aside)?;
    }
    fs::rename(to, &aside)?;
    fs::rename(from, to)?;
    if fs::symlink_metadata(&aside).is_ok_and(|m| m.is_dir()) {
        fs::remove_dir_all(&aside)
    } else {
        fs::remove_file(&aside)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_names_sit_beside_the_final_name() {
        let p = partial_path(Path::new("d/run.mcap"), 42);
        assert_eq!(p, Path::new("d/.run.mcap.partial-42"));
    }

    #[test]
    fn a_second_lock_of_one_name_fails_until_the_first_is_released() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        let first = Lock::take(&path).unwrap();
        let err = Lock::take(&path).unwrap_err().to_string();
        assert!(err.contains("another tca process"), "{err}");
        drop(first);
        assert!(!sibling(&path, "lock").exists());
        Lock::take(&path).unwrap();
    }

    #[test]
    fn a_writer_appears_only_on_commit_and_leaves_nothing_when_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        fs::write(&path, b"old").unwrap();
        let mut w = Writer::create(&path, true).unwrap();
        w.write_all(b"x,y\n").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"old");
        w.commit().unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"x,y\n");
        let mut g = Writer::create(&dir.path().join("b.csv"), false).unwrap();
        g.write_all(b"half").unwrap();
        drop(g);
        // Only a.csv: the abandoned file, its partial and both locks are gone.
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.csv")]);
        // Without force an existing name is refused, as the caller's error.
        let err = Writer::create(&path, false).unwrap_err();
        assert!(err.is_refusal(), "{err}");
        assert!(err.to_string().contains("already exists"), "{err}");
    }

    #[test]
    fn commit_without_force_never_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        let (out, mut f) = Output::create(&path, false).unwrap();
        f.write_all(b"new").unwrap();
        fs::write(&path, b"old").unwrap();
        let tmp = out.partial().to_path_buf();
        assert!(out.commit().is_err());
        assert_eq!(fs::read(&path).unwrap(), b"old");
        assert_eq!(fs::read(&tmp).unwrap(), b"new");
    }

    /// A set's folders move in whole, are refused without force, replace
    /// the old set's under force, and an old set's folder the new set lacks
    /// goes with its files; a folder the set never listed stays.
    #[test]
    fn a_set_moves_replaces_and_removes_its_folders() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let write = |set: &OutputSet, folders: &[&str], text: &str| {
            fs::write(set.stage().join("summary.json"), text).unwrap();
            for f in folders {
                fs::create_dir(set.stage().join(f)).unwrap();
                fs::write(set.stage().join(f).join("a.csv"), text).unwrap();
            }
        };
        let set = OutputSet::begin(&out, false, "analyse", &["summary.json"]).unwrap();
        write(&set, &["lane-0", "lane-1"], "one");
        set.commit().unwrap();
        assert_eq!(fs::read_to_string(out.join("lane-1/a.csv")).unwrap(), "one");
        fs::create_dir(out.join("mine")).unwrap();
        fs::write(out.join("mine/keep.txt"), "x").unwrap();
        let err = OutputSet::begin(&out, false, "analyse", &[]).unwrap_err();
        assert!(err.to_string().contains("lane-0"), "{err}");
        let set = OutputSet::begin(&out, true, "analyse", &["summary.json"]).unwrap();
        write(&set, &["lane-0"], "two");
        set.commit().unwrap();
        assert_eq!(fs::read_to_string(out.join("lane-0/a.csv")).unwrap(), "two");
        assert!(!out.join("lane-1").exists());
        assert!(!out.join(".lane-0.replaced").exists());
        assert_eq!(fs::read_to_string(out.join("mine/keep.txt")).unwrap(), "x");
        let list = fs::read_to_string(out.join(".tca-analyse.outputs")).unwrap();
        assert_eq!(list, "lane-0/\nsummary.json\n");
    }
}
