//! Temporary files: their names, the registry of live ones (removed on SIGINT/SIGTERM), and
//! removal of stale ones whose writer process is gone (after `kill -9` or a power cut).

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Marks our temporary files: `.NAME.nearmiss-PID-N.tmp`.
const MARK: &str = ".nearmiss-";
const SUFFIX: &str = ".tmp";

static LIVE: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

pub(crate) fn temp_path_for(target: &Path, n: u64) -> PathBuf {
    let name = target.file_name().expect("resolved targets have a name");
    let mut temp = std::ffi::OsString::from(".");
    temp.push(name);
    temp.push(format!("{MARK}{}-{n}{SUFFIX}", std::process::id()));
    crate::target::parent_dir(target).join(temp)
}

pub(crate) fn register(temp: &Path) {
    let mut live = LIVE.lock().unwrap_or_else(|p| p.into_inner());
    live.get_or_insert_with(HashSet::new)
        .insert(temp.to_path_buf());
}

pub(crate) fn unregister(temp: &Path) {
    let mut live = LIVE.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(set) = live.as_mut() {
        set.remove(temp);
    }
}

/// The writer process of one of our temporary files named `file_name`, if it is one.
fn writer_pid(file_name: &str) -> Option<u32> {
    let rest = file_name.strip_suffix(SUFFIX)?;
    let (_, tail) = rest.rsplit_once(MARK)?;
    let (pid, n) = tail.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

fn is_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: signal 0 only asks whether the process exists; nothing is sent.
        let r = unsafe { libc::kill(pid, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        true // cannot tell: keep it
    }
}

fn is_stale(file_name: &str) -> bool {
    writer_pid(file_name).is_some_and(|pid| !is_alive(pid))
}

/// Removes stale temporary files of `target` (best effort: a directory we cannot read is left).
pub(crate) fn remove_stale_for(target: &Path) {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    let prefix = format!(".{name}{MARK}");
    let Ok(entries) = std::fs::read_dir(crate::target::parent_dir(target)) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name().to_string_lossy().into_owned();
        if file_name.starts_with(&prefix) && is_stale(&file_name) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Removes every stale temporary file of ours under `dir` (recursively; symlinks are not
/// followed) and returns how many. `--resume` calls it on the run's directory.
pub fn clean_stale(dir: &Path) -> usize {
    let mut removed = 0;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    for entry in entries.flatten() {
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if kind.is_dir() {
            removed += clean_stale(&entry.path());
        } else if kind.is_file()
            && is_stale(&entry.file_name().to_string_lossy())
            && std::fs::remove_file(entry.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// On SIGINT or SIGTERM, removes the temporary files being written and exits with 128 + the
/// signal's number, as a shell reports it. Call once, early in `main` (the CLI does; Python
/// keeps its own SIGINT handling, and dropping a writer there removes its file).
pub fn clean_up_on_signals() -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
        std::thread::Builder::new()
            .name("nearmiss-signals".into())
            .spawn(move || {
                if let Some(signal) = signals.forever().next() {
                    let live = LIVE.lock().unwrap_or_else(|p| p.into_inner());
                    for temp in live.iter().flatten() {
                        let _ = std::fs::remove_file(temp);
                    }
                    eprintln!("interrupted; temporary files removed");
                    std::process::exit(128 + signal);
                }
            })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_our_names_with_a_pid_are_recognised() {
        assert_eq!(writer_pid(".a.parquet.nearmiss-123-4.tmp"), Some(123));
        assert_eq!(
            writer_pid(".a.nearmiss-x.parquet.nearmiss-77-0.tmp"),
            Some(77)
        );
        assert_eq!(writer_pid(".a.parquet.123.4.tmp"), None);
        assert_eq!(writer_pid(".a.parquet.nearmiss-123-4"), None);
        assert_eq!(writer_pid(".a.parquet.nearmiss-abc-4.tmp"), None);
        assert_eq!(writer_pid("notes.tmp"), None);
    }

    #[test]
    fn our_own_process_is_alive() {
        assert!(is_alive(std::process::id()));
        assert!(!is_stale(&format!(
            ".x.nearmiss-{}-0.tmp",
            std::process::id()
        )));
    }
}
