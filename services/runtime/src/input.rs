//! Opening the files evcatch reads (configs, models, recordings, CSVs): only regular files,
//! and whole-file reads capped by size. A FIFO with no writer blocks `open` for ever, and
//! `/dev/zero` or `/dev/urandom` never end, so a mistyped path could hang a service's start
//! or fill the machine's memory; a live stream has its own sources (`tcp://`, `unix://`,
//! `usb:`), so refusing these costs nothing.
//!
//! The type is checked with `stat` before the file is opened (`stat` never blocks on a
//! FIFO), and again on the opened descriptor, so a file swapped in between is refused too.

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// Largest config or calibration file read whole (a deployment config is a few kB).
pub const MAX_CONFIG_BYTES: u64 = 16 << 20;
/// Largest data file read whole (a model of 4096 hidden units is about 270 MB; a track or
/// dataset CSV of a long session a few hundred MB).
pub const MAX_DATA_BYTES: u64 = 2 << 30;

fn refuse(kind: io::ErrorKind, m: &str) -> io::Error {
    io::Error::new(kind, m.to_string())
}

fn check_type(meta: &std::fs::Metadata) -> io::Result<()> {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_file() {
        Ok(())
    } else if t.is_dir() {
        Err(refuse(
            io::ErrorKind::InvalidInput,
            "is a folder, not a file",
        ))
    } else if t.is_fifo() || t.is_socket() {
        Err(refuse(
            io::ErrorKind::InvalidInput,
            "is a pipe or socket, not a regular file",
        ))
    } else {
        Err(refuse(
            io::ErrorKind::InvalidInput,
            "is a device, not a regular file",
        ))
    }
}

/// Opens `path` for reading when it is a regular file (symlinks followed).
pub fn open(path: &Path) -> io::Result<File> {
    check_type(&std::fs::metadata(path)?)?;
    let f = File::open(path)?;
    check_type(&f.metadata()?)?;
    Ok(f)
}

/// The bytes of the regular file `path`, refused when larger than `max_bytes`.
pub fn read(path: &Path, max_bytes: u64) -> io::Result<Vec<u8>> {
    let f = open(path)?;
    let len = f.metadata()?.len();
    let too_big = |n: u64| {
        refuse(
            io::ErrorKind::InvalidData,
            &format!("{n} bytes, more than the {max_bytes} this kind of file may have"),
        )
    };
    if len > max_bytes {
        return Err(too_big(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    // One byte over the cap tells a file that grew while it was read.
    f.take(max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// The UTF-8 text of the regular file `path`, refused when larger than `max_bytes`.
pub fn read_to_string(path: &Path, max_bytes: u64) -> io::Result<String> {
    String::from_utf8(read(path, max_bytes)?).map_err(|_| {
        refuse(
            io::ErrorKind::InvalidData,
            "stream did not contain valid UTF-8",
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_regular_files_within_the_cap_are_read() {
        let dir = std::env::temp_dir().join(format!("evcatch-input-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let file = dir.join("a.toml");
        std::fs::write(&file, "x = 1\n").expect("write");
        assert_eq!(read_to_string(&file, 100).expect("small"), "x = 1\n");
        let e = read(&file, 3).expect_err("over the cap");
        assert!(e.to_string().contains("6 bytes, more than the 3"), "{e}");
        let fifo = dir.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().expect("utf-8")).expect("path");
        // SAFETY: mkfifo on a NUL-terminated path this test owns.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // Would block for ever in `open` without the check: no writer ever comes.
        let e = open(&fifo).expect_err("fifo");
        assert!(e.to_string().contains("pipe or socket"), "{e}");
        for dev in ["/dev/zero", "/dev/null"] {
            let e = read(Path::new(dev), 1 << 20).expect_err("device");
            assert!(e.to_string().contains("is a device"), "{dev}: {e}");
        }
        let e = open(&dir).expect_err("folder");
        assert!(e.to_string().contains("is a folder"), "{e}");
        let bad = dir.join("bad.txt");
        std::fs::write(&bad, [0xffu8, 0xfe]).expect("write");
        assert!(read_to_string(&bad, 100).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
