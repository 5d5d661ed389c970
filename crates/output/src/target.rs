//! What a write would replace: symlinks followed, anything but a regular file refused.

use crate::OutputError;
use std::fs::Permissions;
use std::path::{Path, PathBuf};

/// Symlinks are followed at most this many times (as the kernel's own limit, ELOOP).
const MAX_LINKS: usize = 40;

/// The file a write to `path` replaces: `path` itself, or the end of its chain of symlinks.
/// Refuses directories, devices, FIFOs and sockets, and read-only files unless `force`.
pub(crate) fn resolve(path: &Path, force: bool) -> Result<PathBuf, OutputError> {
    if path.as_os_str().is_empty() || path.file_name().is_none() {
        return Err(OutputError::NotAFilePath(path.to_path_buf()));
    }
    let mut target = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        let meta = match std::fs::symlink_metadata(&target) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(target),
            Err(source) => return Err(OutputError::io(&target, source)),
        };
        let kind = meta.file_type();
        if kind.is_symlink() {
            let link = std::fs::read_link(&target).map_err(|s| OutputError::io(&target, s))?;
            target = parent_dir(&target).join(link);
            continue;
        }
        if kind.is_file() {
            if meta.permissions().readonly() && !force {
                return Err(OutputError::ReadOnly(target));
            }
            return Ok(target);
        }
        return Err(OutputError::NotRegular {
            path: path.to_path_buf(),
            target: (target != path).then_some(target.clone()),
            kind: kind_name(&meta.file_type()),
        });
    }
    Err(OutputError::io(
        path,
        std::io::Error::other("too many levels of symbolic links"),
    ))
}

/// The directory holding `path` (`.` for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// The permissions of an existing regular file, which its replacement keeps.
pub(crate) fn permissions_of(path: &Path) -> Option<Permissions> {
    std::fs::metadata(path).ok().map(|m| m.permissions())
}

fn kind_name(kind: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_char_device() {
            return "a character device";
        }
        if kind.is_block_device() {
            return "a block device";
        }
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_socket() {
            return "a socket";
        }
    }
    if kind.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}
