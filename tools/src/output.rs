//! How every verb writes an output file, in one place.
//!
//! - `-` is standard output, written directly.
//! - A symlink is followed: the file it points to is the target.
//! - A regular file (or an absent one) is replaced atomically: the bytes go to a temporary
//!   beside the target, unique to this process, which is renamed over it once complete and
//!   flushed. A regular file with several hard links is overwritten in place once the
//!   temporary is complete, so every link sees the new contents.
//! - Anything else (a device such as `/dev/null`, a pipe) is opened and written directly; the
//!   node is never replaced.
//! - An output that is one of the verb's inputs (named, or read through its config: the config,
//!   the models, calibration and iceoryx2 files it names, files found beside a recording) or
//!   lies inside an input folder, or two outputs of one verb that are the same file, are
//!   refused before any work (a usage error).
//! - A temporary is removed on failure, on drop, and on SIGINT/SIGTERM (the process then exits
//!   with 130); a full disk shows as the write, flush or sync error of the file.
//!
//! A folder output ([`OutputDir`]) is built under a temporary name beside the target and
//! renamed into place when complete: a reader finds it complete or absent (into an existing
//! folder, its files are renamed in one by one, the summary last).

use crate::cmd::CliError;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Files and folders this process reads ([`note_input`]).
static READ: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Temporaries (files and folders) that exist right now; removed by the signal hook.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Distinguishes the temporaries of one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);
/// Set once the signal hook is installed.
static HOOKED: AtomicBool = AtomicBool::new(false);
/// The process had its own SIGINT/SIGTERM handling before the first output (an IPC tool that
/// stops cooperatively): the hook then exits only while a temporary is live.
static COOPERATIVE: AtomicBool = AtomicBool::new(false);

fn io_err(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Other(format!("{}: {e}", path.display()))
}

/// Follows symlinks (also a dangling one) to the path that will really be written.
fn follow_links(path: &Path) -> Result<PathBuf, CliError> {
    let mut p = path.to_owned();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p).map_err(|e| io_err(path, e))?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(CliError::Usage(format!(
        "{}: too many levels of symbolic links",
        path.display()
    )))
}

/// `(device, inode)` of an existing file, following symlinks.
pub fn identity(path: &Path) -> Option<(u64, u64)> {
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// Whether `path` is written as a file of its own (absent or regular, after following links):
/// not `-` nor a device or pipe, beside which no companion files belong.
pub fn is_file_output(path: &Path) -> bool {
    path.as_os_str() != "-"
        && follow_links(path).is_ok_and(|t| std::fs::metadata(t).map_or(true, |m| m.is_file()))
}

/// Records that this process reads `path` (a config, a file it names, a model, a recording,
/// a file found beside one, a dataset folder): every later output is refused when it is that
/// file or lies inside that folder. The verb that knows its inputs says so where it reads
/// them, so an output is checked against inputs it never named on the command line.
pub fn note_input(path: &Path) {
    if let Ok(mut read) = READ.lock() {
        read.push(path.to_owned());
    }
}

/// `path` made absolute with its folder's links resolved (the file itself need not exist).
fn resolved(path: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(path).ok()?;
    match (abs.parent(), abs.file_name()) {
        (Some(dir), Some(name)) => Some(
            std::fs::canonicalize(dir)
                .map(|d| d.join(name))
                .unwrap_or(abs.clone()),
        ),
        _ => Some(abs),
    }
}

/// Refuses `output` when it is the same file as one of `inputs` or of what the process has
/// read ([`note_input`]; following links), or lies inside a folder it reads, before any work
/// is done.
pub fn refuse_inputs(output: &Path, inputs: &[&Path]) -> Result<(), CliError> {
    if output.as_os_str() == "-" {
        return Ok(());
    }
    let target = follow_links(output)?;
    let out_id = identity(output);
    let out_abs = std::path::absolute(&target).ok();
    let out_real = resolved(&target);
    let read: Vec<PathBuf> = READ.lock().map(|r| r.clone()).unwrap_or_default();
    let noted = read.iter().map(PathBuf::as_path);
    for input in inputs.iter().copied().chain(noted) {
        let same_file = out_id.is_some() && out_id == identity(input);
        let same_name = out_abs.is_some() && out_abs == std::path::absolute(input).ok();
        let inside = std::fs::metadata(input).is_ok_and(|m| m.is_dir())
            && match (&out_real, std::fs::canonicalize(input)) {
                (Some(o), Ok(dir)) => o.starts_with(dir),
                _ => false,
            };
        if same_file || same_name || inside {
            return Err(CliError::Usage(format!(
                "output {} is {} {}: refusing to overwrite it",
                output.display(),
                if inside && !same_file {
                    "inside the input folder"
                } else {
                    "the input"
                },
                input.display()
            )));
        }
    }
    Ok(())
}

/// Checks, before a long job, that `path` can take an output: not an input, not a folder, its
/// folder present (what [`Output::create`] would only find out at the end).
pub fn preflight(path: &Path) -> Result<(), CliError> {
    refuse_inputs(path, &[])?;
    if path.as_os_str() == "-" {
        return Ok(());
    }
    let target = follow_links(path)?;
    if target.is_dir() {
        return Err(CliError::Usage(format!(
            "{}: is a directory",
            path.display()
        )));
    }
    match target.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) if !dir.is_dir() => Err(CliError::Usage(format!(
            "{}: folder {} does not exist",
            path.display(),
            dir.display()
        ))),
        _ => Ok(()),
    }
}

/// Checks, before a long run, that the output folder `path` can be made: not an input, and
/// no file where one of its missing ancestors would go ([`OutputDir::create`] makes those).
pub fn preflight_dir(path: &Path) -> Result<(), CliError> {
    refuse_inputs(path, &[])?;
    let target = follow_links(path)?;
    match target.ancestors().skip(1).find(|a| a.exists()) {
        Some(a) if !a.is_dir() => Err(CliError::Usage(format!(
            "{}: {} is a file, not a folder",
            path.display(),
            a.display()
        ))),
        _ => Ok(()),
    }
}

/// Refuses two outputs of one verb that are the same file (the later would silently win).
pub fn refuse_same_outputs(outputs: &[&Path]) -> Result<(), CliError> {
    for (i, a) in outputs.iter().enumerate() {
        if a.as_os_str() == "-" {
            continue;
        }
        refuse_inputs(a, &outputs[..i]).map_err(|_| {
            CliError::Usage(format!("{} is given as two different outputs", a.display()))
        })?;
    }
    Ok(())
}

/// Removes every live temporary; on a signal, then exits with 130.
fn on_signal() {
    let live = match LIVE.lock() {
        Ok(mut l) => std::mem::take(&mut *l),
        Err(_) => vec![],
    };
    for p in &live {
        remove_any(p);
    }
    if !live.is_empty() || !COOPERATIVE.load(Ordering::SeqCst) {
        eprintln!("evcatch: interrupted; outputs not written");
        std::process::exit(130);
    }
}

/// Removes every temporary this process is writing (a command ending abruptly: a closed
/// stdout).
pub fn remove_temporaries() {
    // `try_lock`: called from a panic hook, which may run on a thread that holds it.
    let live = LIVE.try_lock().map(|l| l.clone()).unwrap_or_default();
    for p in &live {
        remove_any(p);
    }
}

fn remove_any(p: &Path) {
    if p.is_dir() {
        let _ = std::fs::remove_dir_all(p);
    } else {
        let _ = std::fs::remove_file(p);
    }
}

fn register(p: &Path) {
    if !HOOKED.swap(true, Ordering::SeqCst) {
        COOPERATIVE.store(evcatch_runtime::signals::is_installed(), Ordering::SeqCst);
        // Failing to hook (another handler owns the signals) only loses the cleanup on Ctrl-C.
        let _ = evcatch_runtime::signals::set_hook(on_signal);
    }
    if let Ok(mut l) = LIVE.lock() {
        l.push(p.to_owned());
    }
}

fn unregister(p: &Path) {
    if let Ok(mut l) = LIVE.lock() {
        l.retain(|q| q != p);
    }
}

/// A temporary name beside `target`, unique to this process and call.
fn temporary_beside(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    target.with_file_name(format!(".{name}.{}-{n}.partial", std::process::id()))
}

enum Kind {
    /// Write the temporary, rename it over the target.
    Replace { tmp: PathBuf },
    /// Write the temporary, then copy it into the existing (hard-linked) target.
    InPlace { tmp: PathBuf },
    /// Write the target itself (device, pipe).
    Direct,
    /// Standard output.
    Stdout,
}

/// An output file being written; nothing appears under its name until [`Output::commit`].
pub struct Output {
    shown: PathBuf,
    target: PathBuf,
    kind: Kind,
    file: Option<BufWriter<File>>,
    done: bool,
}

impl Output {
    /// Opens `path` (see the module's rules), refusing it when it is one of `inputs`.
    pub fn create(path: &Path, inputs: &[&Path]) -> Result<Output, CliError> {
        refuse_inputs(path, inputs)?;
        if path.as_os_str() == "-" {
            return Ok(Output {
                shown: path.to_owned(),
                target: path.to_owned(),
                kind: Kind::Stdout,
                file: None,
                done: false,
            });
        }
        let target = follow_links(path)?;
        let meta = std::fs::metadata(&target).ok();
        let ft = meta.as_ref().map(|m| m.file_type());
        if ft.is_some_and(|t| t.is_dir()) {
            return Err(CliError::Usage(format!(
                "{}: is a directory",
                path.display()
            )));
        }
        let regular = ft.is_none_or(|t| t.is_file());
        if !regular {
            let special = ft.is_some_and(|t| {
                t.is_char_device() || t.is_block_device() || t.is_fifo() || t.is_socket()
            });
            debug_assert!(special);
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(&target)
                .map_err(|e| io_err(path, e))?;
            return Ok(Output {
                shown: path.to_owned(),
                target,
                kind: Kind::Direct,
                file: Some(BufWriter::with_capacity(1 << 20, f)),
                done: false,
            });
        }
        let tmp = temporary_beside(&target);
        // Known to the signal hook before it exists: a signal the moment it appears removes it.
        register(&tmp);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| {
                unregister(&tmp);
                io_err(path, e)
            })?;
        if let Some(m) = &meta {
            // The replacement keeps the permissions of the file it replaces.
            let _ = f.set_permissions(m.permissions());
        }
        let kind = match &meta {
            Some(m) if m.nlink() > 1 => Kind::InPlace { tmp },
            _ => Kind::Replace { tmp },
        };
        Ok(Output {
            shown: path.to_owned(),
            target,
            kind,
            file: Some(BufWriter::with_capacity(1 << 20, f)),
            done: false,
        })
    }

    /// For a recording that SIGINT/SIGTERM ends rather than aborts (`convert tcp://… out`
    /// "until Ctrl-C"): the signal hook leaves this temporary alone, the verb sees the shutdown
    /// request, finishes and commits. Only for a process that handles signals cooperatively.
    pub fn finish_on_signal(&self) {
        if let Kind::Replace { tmp } | Kind::InPlace { tmp } = &self.kind {
            unregister(tmp);
        }
    }

    /// A second writer onto the same open file (or standard output), for a consumer that takes
    /// its writer by value; flush it (or finish its owner) before [`Output::commit`].
    pub fn detached_writer(&mut self) -> Result<Box<dyn Write>, CliError> {
        match &mut self.file {
            Some(w) => {
                w.flush().map_err(|e| io_err(&self.shown, e))?;
                let f = w
                    .get_ref()
                    .try_clone()
                    .map_err(|e| io_err(&self.shown, e))?;
                Ok(Box::new(BufWriter::with_capacity(1 << 20, f)))
            }
            None => Ok(Box::new(std::io::stdout())),
        }
    }

    /// Flushes, syncs a file (a full disk shows here at the latest) and puts it in place.
    pub fn commit(mut self) -> Result<(), CliError> {
        let shown = self.shown.clone();
        let err = |e: std::io::Error| io_err(&shown, e);
        match self.file.take() {
            Some(w) => {
                let f = w.into_inner().map_err(|e| err(e.into_error()))?;
                if !matches!(self.kind, Kind::Direct) {
                    f.sync_all().map_err(err)?;
                } else if let Err(e) = f.sync_all() {
                    // A device or pipe may not sync (EINVAL); a full device says ENOSPC.
                    if e.raw_os_error() == Some(libc::ENOSPC) {
                        return Err(err(e));
                    }
                }
            }
            None => std::io::stdout().flush().map_err(err)?,
        }
        match &self.kind {
            Kind::Replace { tmp } => std::fs::rename(tmp, &self.target).map_err(err)?,
            Kind::InPlace { tmp } => {
                let mut src = File::open(tmp).map_err(err)?;
                let mut dst = std::fs::OpenOptions::new()
                    .write(true)
                    .truncate(true)
                    .open(&self.target)
                    .map_err(err)?;
                std::io::copy(&mut src, &mut dst).map_err(err)?;
                dst.sync_all().map_err(err)?;
                let _ = std::fs::remove_file(tmp);
            }
            Kind::Direct | Kind::Stdout => {}
        }
        if let Kind::Replace { tmp } | Kind::InPlace { tmp } = &self.kind {
            unregister(tmp);
        }
        self.done = true;
        Ok(())
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.file {
            Some(f) => f.write(buf),
            None => std::io::stdout().write(buf),
        }
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.write_all(buf),
            None => std::io::stdout().write_all(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => std::io::stdout().flush(),
        }
    }
}

/// MCAP's writer seeks back over what it wrote; a temporary or a device seeks, a pipe or
/// standard output says it cannot.
impl std::io::Seek for Output {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        match &mut self.file {
            Some(f) => f.seek(pos),
            None => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                "standard output cannot seek",
            )),
        }
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        if self.done {
            return;
        }
        if let Kind::Replace { tmp } | Kind::InPlace { tmp } = &self.kind {
            self.file = None;
            let _ = std::fs::remove_file(tmp);
            unregister(tmp);
        }
    }
}

/// Writes `bytes` to `path` by the module's rules, refusing it when it is one of `inputs`.
pub fn write_file(path: &Path, bytes: &[u8], inputs: &[&Path]) -> Result<(), CliError> {
    let mut out = Output::create(path, inputs)?;
    out.write_all(bytes).map_err(|e| io_err(path, e))?;
    out.commit()
}

/// A folder output built under a temporary name beside it and renamed into place when
/// complete.
pub struct OutputDir {
    target: PathBuf,
    tmp: PathBuf,
    done: bool,
}

impl OutputDir {
    /// Creates the temporary folder for `path`.
    pub fn create(path: &Path) -> Result<OutputDir, CliError> {
        refuse_inputs(path, &[])?;
        let target = follow_links(path)?;
        if target.exists() && !target.is_dir() {
            return Err(CliError::Usage(format!(
                "{}: exists and is not a folder",
                path.display()
            )));
        }
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| io_err(path, e))?;
        }
        let tmp = temporary_beside(&target);
        register(&tmp);
        std::fs::create_dir(&tmp).map_err(|e| {
            unregister(&tmp);
            io_err(path, e)
        })?;
        Ok(OutputDir {
            target,
            tmp,
            done: false,
        })
    }

    /// Where to write the folder's files until it is committed.
    pub fn dir(&self) -> &Path {
        &self.tmp
    }

    /// Puts the complete folder in place. Into an existing folder, each entry is renamed into
    /// place (a file or folder of the same name replaced, other entries kept), the one named
    /// `last` at the end and its old version removed first: a reader that finds `last` finds
    /// every other entry of the same run.
    pub fn commit(mut self, last: Option<&str>) -> Result<(), CliError> {
        let err = |e: std::io::Error| io_err(&self.target, e);
        let empty = std::fs::read_dir(&self.target).map_or(true, |mut d| d.next().is_none());
        if empty {
            if self.target.exists() {
                std::fs::remove_dir(&self.target).map_err(err)?;
            }
            std::fs::rename(&self.tmp, &self.target).map_err(err)?;
        } else {
            let mut names: Vec<_> = std::fs::read_dir(&self.tmp)
                .map_err(err)?
                .filter_map(|e| e.ok().map(|e| e.file_name()))
                .collect();
            names.sort_by_key(|n| (last.is_some_and(|l| n.as_os_str() == l), n.clone()));
            if let Some(l) = last {
                remove_any(&self.target.join(l));
            }
            for n in names {
                let to = self.target.join(&n);
                // rename() replaces a file but not a non-empty folder.
                if to.is_dir() {
                    std::fs::remove_dir_all(&to).map_err(err)?;
                }
                std::fs::rename(self.tmp.join(&n), to).map_err(err)?;
            }
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
        unregister(&self.tmp);
        self.done = true;
        Ok(())
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.tmp);
            unregister(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sandbox(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("evcatch-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .expect("readable")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_regular_file_is_replaced_only_on_commit_and_a_dropped_output_leaves_nothing() {
        let d = sandbox("regular");
        let p = d.join("a.csv");
        std::fs::write(&p, "old").expect("write");
        let mut o = Output::create(&p, &[]).expect("opens");
        o.write_all(b"new").expect("writes");
        assert_eq!(std::fs::read_to_string(&p).expect("read"), "old");
        o.commit().expect("commits");
        assert_eq!(std::fs::read_to_string(&p).expect("read"), "new");
        let mut o = Output::create(&p, &[]).expect("opens");
        o.write_all(b"half").expect("writes");
        drop(o);
        assert_eq!(std::fs::read_to_string(&p).expect("read"), "new");
        assert_eq!(entries(&d), vec!["a.csv"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlink_is_followed_and_a_hard_link_keeps_sharing_the_new_contents() {
        let d = sandbox("links");
        let real = d.join("real.csv");
        std::fs::write(&real, "old").expect("write");
        let link = d.join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).expect("symlink");
        write_file(&link, b"via link", &[]).expect("writes");
        assert!(
            std::fs::symlink_metadata(&link)
                .expect("exists")
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&real).expect("read"), "via link");
        let hard = d.join("hard.csv");
        std::fs::hard_link(&real, &hard).expect("hard link");
        write_file(&hard, b"both", &[]).expect("writes");
        assert_eq!(std::fs::read_to_string(&real).expect("read"), "both");
        assert_eq!(identity(&real), identity(&hard));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_device_is_written_not_replaced_and_a_full_one_is_an_error() {
        write_file(Path::new("/dev/null"), b"x", &[]).expect("writes to /dev/null");
        let m = std::fs::metadata("/dev/null").expect("exists");
        assert!(m.file_type().is_char_device());
        if Path::new("/dev/full").exists() {
            let e = write_file(Path::new("/dev/full"), b"x", &[]);
            assert!(e.is_err(), "/dev/full reported success");
        }
    }

    #[test]
    fn an_output_that_is_an_input_or_another_output_is_refused() {
        let d = sandbox("refuse");
        let rec = d.join("rec.txt");
        std::fs::write(&rec, "1 2 3 1\n").expect("write");
        let e = Output::create(&rec, &[&rec]).err().expect("refused");
        assert!(matches!(e, CliError::Usage(_)));
        let link = d.join("alias.txt");
        std::os::unix::fs::symlink(&rec, &link).expect("symlink");
        assert!(Output::create(&link, &[&rec]).is_err());
        let x = d.join("x.csv");
        assert!(refuse_same_outputs(&[&x, &d.join("y.csv")]).is_ok());
        assert!(refuse_same_outputs(&[&x, &d.join(".").join("x.csv")]).is_err());
        assert_eq!(std::fs::read_to_string(&rec).expect("read"), "1 2 3 1\n");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn two_outputs_of_one_name_use_different_temporaries() {
        let d = sandbox("unique");
        let p = d.join("o.txt");
        let mut a = Output::create(&p, &[]).expect("opens");
        let mut b = Output::create(&p, &[]).expect("opens");
        a.write_all(b"a").expect("writes");
        b.write_all(b"b").expect("writes");
        b.commit().expect("commits");
        a.commit().expect("commits");
        assert_eq!(std::fs::read_to_string(&p).expect("read"), "a");
        assert_eq!(entries(&d), vec!["o.txt"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_folder_output_is_complete_or_absent() {
        let d = sandbox("dir");
        let out = d.join("eval");
        let o = OutputDir::create(&out).expect("creates");
        std::fs::write(o.dir().join("summary.json"), "{}").expect("write");
        assert!(!out.exists());
        drop(o);
        assert!(!out.exists());
        assert!(entries(&d).is_empty());
        let o = OutputDir::create(&out).expect("creates");
        std::fs::write(o.dir().join("summary.json"), "{}").expect("write");
        o.commit(Some("summary.json")).expect("commits");
        assert!(out.join("summary.json").exists());
        std::fs::write(out.join("mine.txt"), "kept").expect("write");
        let o = OutputDir::create(&out).expect("creates again");
        std::fs::write(o.dir().join("new.json"), "{}").expect("write");
        std::fs::write(o.dir().join("summary.json"), "new").expect("write");
        o.commit(Some("summary.json")).expect("updates");
        assert!(out.join("new.json").exists() && out.join("mine.txt").exists());
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).expect("read"),
            "new"
        );
        assert_eq!(entries(&d), vec!["eval"]);
        // A folder inside (a dataset's split) is replaced whole, not merged into.
        std::fs::create_dir(out.join("train")).expect("mkdir");
        std::fs::write(out.join("train/old.csv"), "old").expect("write");
        let o = OutputDir::create(&out).expect("creates a third time");
        std::fs::create_dir(o.dir().join("train")).expect("mkdir");
        std::fs::write(o.dir().join("train/events.csv"), "new").expect("write");
        o.commit(Some("summary.json")).expect("replaces the folder");
        assert_eq!(entries(&out.join("train")), vec!["events.csv"]);
        assert!(out.join("mine.txt").exists() && out.join("new.json").exists());
        assert!(
            !out.join("summary.json").exists(),
            "the old summary does not describe the new files"
        );
        assert_eq!(entries(&d), vec!["eval"]);
        let _ = std::fs::remove_dir_all(&d);
    }
}
