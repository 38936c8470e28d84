//! Opening the files a user names (recordings, configurations, key files) without being
//! made to hang or to allocate without bound: only regular files are read (a FIFO or a
//! device at the path is refused without blocking in `open`), and text files are read up
//! to a stated size (README, "Reliability").
use std::fs::File;
use std::io::{Error, ErrorKind, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// Largest configuration file read (plant, controller, taps, tuning files): 16 MiB.
pub const MAX_CONFIG_BYTES: u64 = 16 << 20;

/// What a path is, when it is not a regular file (for the error).
fn kind_of(t: std::fs::FileType) -> &'static str {
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// An I/O error as a user reads it: a full disk said in so many words (ENOSPC, EDQUOT).
pub fn describe_io(e: &std::io::Error) -> String {
    match e.kind() {
        ErrorKind::StorageFull | ErrorKind::QuotaExceeded => format!("the disk is full ({e})"),
        _ => e.to_string(),
    }
}

/// Opens `path` for reading if it is a regular file. The open does not block (O_NONBLOCK,
/// which a regular file ignores), so a FIFO with no writer is refused at once.
pub fn open_regular(path: &Path) -> std::io::Result<File> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)?;
    let t = file.metadata()?.file_type();
    if !t.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!("{}, not a regular file", kind_of(t)),
        ));
    }
    Ok(file)
}

/// A regular file of at most `max_bytes` as UTF-8 text.
pub fn read_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let file = open_regular(path)?;
    let mut text = String::new();
    file.take(max_bytes + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("larger than the {max_bytes} bytes allowed"),
        ));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("levsim-files-{name}-{}", std::process::id()))
    }

    #[test]
    fn a_full_disk_is_named() {
        use std::io::Write;
        let mut full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let e = full.write_all(b"x").and_then(|_| full.flush()).unwrap_err();
        assert!(
            describe_io(&e).starts_with("the disk is full (No space left on device"),
            "{e}"
        );
    }

    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let p = scratch("fifo");
        let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_text(&p, 100).unwrap_err();
        let _ = std::fs::remove_file(&p);
        assert_eq!(e.to_string(), "a FIFO, not a regular file");
    }

    #[test]
    fn devices_and_directories_are_refused_and_sizes_capped() {
        let e = read_text(Path::new("/dev/zero"), 100).unwrap_err();
        assert_eq!(e.to_string(), "a character device, not a regular file");
        let e = open_regular(Path::new("/")).unwrap_err();
        assert_eq!(e.to_string(), "a directory, not a regular file");
        let p = scratch("big");
        std::fs::write(&p, "x".repeat(101)).unwrap();
        let e = read_text(&p, 100).unwrap_err();
        assert_eq!(read_text(&p, 101).unwrap().len(), 101);
        let _ = std::fs::remove_file(&p);
        assert_eq!(e.to_string(), "larger than the 100 bytes allowed");
    }
}
