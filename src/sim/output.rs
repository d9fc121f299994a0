//! Writing into an output folder without following links (issue 24: `run`, `campaign` and
//! `view` wrote through a `log.csv`, `summary.json`, ... symlink planted in an existing
//! output folder, overwriting files outside it).
//!
//! Every file is first written to a fresh temporary file in the folder (created with
//! `create_new`, which fails on any existing entry, a dangling link included, instead of
//! following it), then renamed over its name: a rename replaces a link by the file, it never
//! writes through it. The file name must be one plain path component.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static SERIAL: AtomicU64 = AtomicU64::new(0);

fn plain(name: &str) -> io::Result<()> {
    let ok = !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains(['/', '\\', '\0'])
        && Path::new(name).components().count() == 1;
    if ok {
        Ok(())
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{name:?} is not a plain file name"),
        ))
    }
}

/// A fresh temporary file in `dir` (created, empty) for `name`.
fn fresh(dir: &Path, name: &str) -> io::Result<(PathBuf, std::fs::File)> {
    plain(name)?;
    loop {
        let n = SERIAL.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".{name}.{}-{n}.tmp", std::process::id()));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
}

/// Write `bytes` to `dir/name` (temporary file, then rename: never through a link).
pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> io::Result<()> {
    let (tmp, mut f) = fresh(dir, name)?;
    let r = f.write_all(bytes).and_then(|_| f.flush());
    drop(f);
    finish(r, &tmp, &dir.join(name))
}

/// Write `dir/name` through `fill`, which writes the file at the path it is given (a
/// temporary file that exists and is empty; plotting back-ends take paths), then rename.
pub fn write_with<E: From<io::Error>>(
    dir: &Path,
    name: &str,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let (tmp, f) = fresh(dir, name)?;
    drop(f);
    match fill(&tmp) {
        Ok(()) => Ok(finish(Ok(()), &tmp, &dir.join(name))?),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn finish(r: io::Result<()>, tmp: &Path, dest: &Path) -> io::Result<()> {
    let r = r.and_then(|_| {
        // a link planted where the temporary file was is not followed by the rename either;
        // refuse anything but the regular file we made
        let m = std::fs::symlink_metadata(tmp)?;
        if !m.file_type().is_file() {
            return Err(io::Error::other(format!(
                "{} changed under us",
                tmp.display()
            )));
        }
        std::fs::rename(tmp, dest)
    });
    if r.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    r
}

/// Read `path` only if it is a regular file (not a link, FIFO or device) of at most
/// `max_bytes` bytes.
pub fn read_bounded(path: &Path, max_bytes: u64) -> io::Result<String> {
    use std::io::Read;
    let m = std::fs::symlink_metadata(path)?;
    if !m.file_type().is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "not a regular file (links, FIFOs and devices are not read)",
        ));
    }
    if m.len() > max_bytes {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{} bytes, at most {max_bytes}", m.len()),
        ));
    }
    let f = std::fs::File::open(path)?;
    let mut text = String::new();
    // bounded again while reading: the file may grow after the check
    f.take(max_bytes + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("more than {max_bytes} bytes"),
        ));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn a_link_in_the_folder_is_replaced_not_followed() {
        let base = std::env::temp_dir().join(format!("flotilla_output_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(&base).unwrap();
        struct D(PathBuf);
        impl D {
            fn path(&self) -> &Path {
                &self.0
            }
        }
        impl Drop for D {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
        let d = D(base);
        let outside = d.path().join("outside.txt");
        std::fs::write(&outside, "keep").unwrap();
        let out = d.path().join("out");
        std::fs::create_dir(&out).unwrap();
        std::os::unix::fs::symlink(&outside, out.join("log.csv")).unwrap();
        std::os::unix::fs::symlink(d.path().join("dangling"), out.join("trace.ron")).unwrap();
        write(&out, "log.csv", b"new").unwrap();
        write_with(&out, "trace.ron", |p| std::fs::write(p, "t")).unwrap();
        assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
        assert!(!d.path().join("dangling").exists());
        assert_eq!(std::fs::read_to_string(out.join("log.csv")).unwrap(), "new");
        assert!(
            std::fs::symlink_metadata(out.join("log.csv"))
                .unwrap()
                .is_file()
        );
        assert!(write(&out, "../x", b"").is_err());
        // only our files are left: no temporaries
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
        // reading refuses links and large files
        assert!(read_bounded(&d.path().join("outside.txt"), 3).is_err());
        std::os::unix::fs::symlink(&outside, d.path().join("l")).unwrap();
        assert!(read_bounded(&d.path().join("l"), 100).is_err());
        assert_eq!(read_bounded(&outside, 4).unwrap(), "keep");
    }
}
