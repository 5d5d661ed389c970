use super::*;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nearmiss-output-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn writes_and_replaces_regular_files_leaving_no_temp_file() {
    let dir = scratch("regular");
    let path = dir.join("a.json");
    write(&path, b"one").unwrap();
    write(&path, b"two").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"two");
    assert!(temp_files(&dir).is_empty());
}

#[cfg(unix)]
#[test]
fn a_replaced_file_keeps_its_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch("mode");
    let path = dir.join("a.csv");
    write(&path, b"one").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
    write(&path, b"two").unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o640);
}

#[cfg(unix)]
#[test]
fn symlinks_are_followed_and_stay_links() {
    let dir = scratch("link");
    std::fs::create_dir(dir.join("real")).unwrap();
    let real = dir.join("real").join("data.parquet");
    std::fs::write(&real, b"old").unwrap();
    let link = dir.join("link.parquet");
    std::os::unix::fs::symlink("real/data.parquet", &link).unwrap();
    write(&link, b"new").unwrap();
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read(&real).unwrap(), b"new");
    // A dangling link creates the file it points to, as the shell's `>` does.
    let dangling = dir.join("dangling.json");
    std::os::unix::fs::symlink("real/new.json", &dangling).unwrap();
    write(&dangling, b"{}").unwrap();
    assert_eq!(std::fs::read(dir.join("real/new.json")).unwrap(), b"{}");
    assert!(temp_files(&dir).is_empty() && temp_files(&dir.join("real")).is_empty());
}

#[cfg(unix)]
#[test]
fn devices_fifos_and_directories_are_refused_and_left_alone() {
    use std::os::unix::fs::FileTypeExt;
    let e = write(Path::new("/dev/null"), b"x").unwrap_err();
    assert!(matches!(e, OutputError::NotRegular { .. }), "{e}");
    assert!(e.is_user_error());
    assert!(e.to_string().contains("character device"), "{e}");
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());

    let dir = scratch("special");
    let fifo = dir.join("pipe");
    let status = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(status.success());
    let e = write(&fifo, b"x").unwrap_err();
    assert!(e.to_string().contains("FIFO"), "{e}");
    // Through a link, the message names both.
    std::os::unix::fs::symlink(&fifo, dir.join("to-pipe")).unwrap();
    let e = write(&dir.join("to-pipe"), b"x").unwrap_err();
    assert!(e.to_string().contains("a link to"), "{e}");
    std::fs::create_dir(dir.join("sub")).unwrap();
    let e = write(&dir.join("sub"), b"x").unwrap_err();
    assert!(e.to_string().contains("a directory"), "{e}");
    assert!(temp_files(&dir).is_empty());
}

#[test]
fn read_only_files_are_refused_unless_forced() {
    let dir = scratch("readonly");
    let path = dir.join("results.json");
    std::fs::write(&path, b"keep").unwrap();
    let mut perms = std::fs::metadata(&path).unwrap().permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&path, perms).unwrap();
    let e = write(&path, b"x").unwrap_err();
    assert!(matches!(e, OutputError::ReadOnly(_)), "{e}");
    assert!(e.to_string().contains("--force"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), b"keep");
    // `set_force` is process-wide (tests run in parallel), so check the resolution directly.
    assert_eq!(target::resolve(&path, true).unwrap(), path);
}

#[test]
fn a_dropped_writer_leaves_the_target_and_no_temp_file() {
    let dir = scratch("dropped");
    let path = dir.join("a.bin");
    std::fs::write(&path, b"old").unwrap();
    let mut f = AtomicFile::create(&path).unwrap();
    f.write_all(b"half").unwrap();
    assert_eq!(temp_files(&dir).len(), 1);
    drop(f);
    assert!(temp_files(&dir).is_empty());
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
}

#[test]
fn stale_temp_files_of_dead_writers_are_removed_and_live_ones_kept() {
    let dir = scratch("stale");
    let path = dir.join("a.parquet");
    // No process has this id (above any pid_max).
    let dead = dir.join(".a.parquet.nearmiss-4294967294-0.tmp");
    let live = dir.join(format!(
        ".a.parquet.nearmiss-{}-999999.tmp",
        std::process::id()
    ));
    let other = dir.join(".b.parquet.nearmiss-4294967294-0.tmp");
    let unrelated = dir.join(".a.parquet.4294967294.0.tmp");
    for p in [&dead, &live, &other, &unrelated] {
        std::fs::write(p, b"x").unwrap();
    }
    write(&path, b"new").unwrap();
    assert!(
        !dead.exists(),
        "the next write of the same target removes it"
    );
    assert!(live.exists() && other.exists() && unrelated.exists());
    std::fs::create_dir(dir.join("sub")).unwrap();
    std::fs::write(dir.join("sub/.c.nearmiss-4294967294-3.tmp"), b"x").unwrap();
    assert_eq!(clean_stale(&dir), 2);
    assert!(live.exists() && unrelated.exists());
}

#[test]
fn missing_directories_are_the_users_error_and_disk_full_is_not() {
    let dir = scratch("missing");
    let e = write(&dir.join("no/such/dir/a.json"), b"x").unwrap_err();
    assert!(e.is_user_error(), "{e}");
    assert!(e.to_string().contains("no/such/dir"), "{e}");
    let e = check_writable(&dir.join("no/a.json")).unwrap_err();
    assert!(e.is_user_error());
    assert!(check_writable(&dir.join("a.json")).is_ok());
    let full = OutputError::io(&dir, std::io::Error::from(std::io::ErrorKind::StorageFull));
    assert!(!full.is_user_error());
    assert!(full.to_string().contains("no space left"), "{full}");
}

#[cfg(target_os = "linux")]
#[test]
fn disk_full_is_reported_as_such() {
    // /dev/full fails every write with ENOSPC; a temp file cannot be made there, so write
    // through std and classify the error as the writer does.
    let e = std::fs::write("/dev/full", b"x").unwrap_err();
    let e = OutputError::io(Path::new("/dev/full"), e);
    assert!(matches!(e, OutputError::NoSpace(_)), "{e}");
}

#[test]
fn hashes_are_sha256() {
    assert_eq!(
        sha256(b"abc"),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
    let dir = scratch("hash");
    std::fs::write(dir.join("f"), b"abc").unwrap();
    assert_eq!(sha256_file(&dir.join("f")).unwrap(), sha256(b"abc"));
}
