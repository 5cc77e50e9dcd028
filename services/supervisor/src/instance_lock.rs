//! One supervisor per deployment instance: a lock file beside iceoryx2's own files (under its
//! root, named by its prefix and the instance), held with `flock` for the process's life. A
//! second `evcatch run` of the same instance then fails at once with "a deployment named X is
//! already running (pid N)" instead of an iceoryx2 error from deep in the control service; a
//! crashed supervisor releases the lock with its last file descriptor, and a clean one removes
//! the file.

use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock file this process holds, if any (`evcatch run` takes it before the supervisor's
/// logging starts; the supervisor shell in the same process then finds it held here).
static HELD_HERE: std::sync::Mutex<Option<PathBuf>> = std::sync::Mutex::new(None);

/// The held lock; dropping it removes the file and releases the lock.
#[derive(Debug)]
pub struct InstanceLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl Drop for InstanceLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        if let Ok(mut h) = HELD_HERE.lock() {
            *h = None;
        }
    }
}

/// The lock file of `instance` under iceoryx2 `root` with file `prefix`.
pub fn lock_path(root: &Path, prefix: &str, instance: &str) -> PathBuf {
    root.join(format!("{prefix}{instance}.supervisor.lock"))
}

/// Takes the instance's lock, or says who holds it; `None` when this process holds it already.
pub fn acquire(root: &Path, prefix: &str, instance: &str) -> Result<Option<InstanceLock>, String> {
    let path = lock_path(root, prefix, instance);
    let mut here = HELD_HERE
        .lock()
        .map_err(|_| "instance lock poisoned".to_string())?;
    if here.as_ref() == Some(&path) {
        return Ok(None);
    }
    std::fs::create_dir_all(root).map_err(|e| format!("{}: {e}", root.display()))?;
    let mut f = loop {
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        // SAFETY: flock on a descriptor this function owns; no memory is involved.
        let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            let mut text = String::new();
            let _ = f.read_to_string(&mut text);
            let pid = text.trim();
            return Err(if pid.is_empty() {
                format!("a deployment named {instance} is already running")
            } else {
                format!("a deployment named {instance} is already running (pid {pid})")
            });
        }
        // `evcatch clean` may have removed a stale file between the open and the lock: a lock
        // on that unlinked file guards nothing, so open the name again.
        if same_file(&f, &path) {
            break f;
        }
    };
    f.set_len(0)
        .and_then(|_| f.rewind())
        .and_then(|_| writeln!(f, "{}", std::process::id()))
        .and_then(|_| f.flush())
        .map_err(|e| format!("{}: {e}", path.display()))?;
    *here = Some(path.clone());
    Ok(Some(InstanceLock { path, _file: f }))
}

fn same_file(f: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Removes the lock file of `instance` when no live process holds it (a supervisor killed with
/// SIGKILL leaves the file, unlocked); `Ok(true)` when a stale file was removed. A held lock is
/// left alone: that deployment is running.
pub fn remove_stale(root: &Path, prefix: &str, instance: &str) -> Result<bool, String> {
    let path = lock_path(root, prefix, instance);
    let f = match std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&path)
    {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    // SAFETY: flock on a descriptor this function owns; no memory is involved.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Ok(false);
    }
    // Removed while locked, so a `run` starting now either locked it first (and this returned
    // above) or opens a fresh file after this removal.
    std::fs::remove_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(true)
}

/// Takes the lock of the deployment `file`/`dep` describe.
pub fn acquire_for(
    file: &evcatch_runtime::ConfigFile,
    dep: &evcatch_runtime::DeploymentConfig,
) -> Result<Option<InstanceLock>, String> {
    let cfg = evcatch_runtime::ipc::iceoryx2_config(file, dep).map_err(|e| e.to_string())?;
    let root = PathBuf::from(cfg.global.root_path().to_string());
    let prefix = cfg.global.prefix.to_string();
    acquire(&root, &prefix, &dep.instance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_told_the_first_ones_pid_and_a_released_lock_leaves_nothing() {
        let root = std::env::temp_dir().join(format!("evcatch-lock-{}", std::process::id()));
        let first = acquire(&root, "t_", "one").expect("first");
        assert!(first.is_some());
        assert!(acquire(&root, "t_", "one").expect("held here").is_none());
        // Another open file description is another holder, as another process would be.
        let f = std::fs::File::open(lock_path(&root, "t_", "one")).expect("exists");
        // SAFETY: flock on a descriptor this test owns.
        let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        assert_ne!(r, 0, "the lock is held");
        let text = std::fs::read_to_string(lock_path(&root, "t_", "one")).expect("read");
        assert_eq!(text.trim(), std::process::id().to_string());
        drop(first);
        assert!(!lock_path(&root, "t_", "one").exists());
        assert!(acquire(&root, "t_", "one").expect("free again").is_some());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn only_a_lock_file_nobody_holds_is_removed_as_stale() {
        // Without `acquire`: its process-wide slot is the other test's.
        let root = std::env::temp_dir().join(format!("evcatch-stale-{}", std::process::id()));
        std::fs::create_dir_all(&root).expect("root");
        assert!(!remove_stale(&root, "t_", "two").expect("no file"));
        let path = lock_path(&root, "t_", "two");
        std::fs::write(&path, "12345\n").expect("write");
        let holder = std::fs::File::open(&path).expect("open");
        // SAFETY: flock on a descriptor this test owns.
        let r = unsafe { libc::flock(holder.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        assert_eq!(r, 0);
        assert!(!remove_stale(&root, "t_", "two").expect("held"));
        assert!(path.exists(), "a running deployment's lock stays");
        // What a SIGKILLed supervisor leaves: the file, with no lock on it.
        drop(holder);
        assert!(remove_stale(&root, "t_", "two").expect("stale"));
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(&root);
    }
}
