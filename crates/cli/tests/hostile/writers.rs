//! Hostile-input tests: outputs (issue 16, classes 1, 4, 5, 6, 12) — writers that never replace
//! what is not a regular file, resumes that refuse other inputs, checkpoints that are never
//! torn, temporary files that never leak, identical models in identical bytes.

use crate::common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn temp_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).expect("dir").flatten() {
        let path = entry.path();
        if entry.file_type().expect("type").is_dir() {
            found.extend(temp_files(&path));
        } else if entry.file_name().to_string_lossy().ends_with(".tmp") {
            found.push(path);
        }
    }
    found
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().expect("mkfifo");
    assert!(ok.success());
}

fn is_fifo(path: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_fifo())
}

fn collect(
    scenario: &str,
    mode: &str,
    episodes: &str,
    seed: &str,
    out: &Path,
) -> std::process::Output {
    nearmiss(&[
        "collect",
        "--scenario",
        scenario,
        "--mode",
        mode,
        "--episodes",
        episodes,
        "--seed",
        seed,
        "--out",
        s(out),
        "--quiet",
    ])
}

/// Class 1: every command that writes refuses a FIFO (as it would a device such as /dev/null —
/// not used here, so that running this suite against an old build as root cannot replace the
/// machine's /dev/null), exits 2, and leaves it a FIFO.
#[test]
fn no_command_replaces_a_fifo() {
    let dir = scratch("writers-fifo");
    let fifo = |name: &str| {
        let p = dir.join(name);
        mkfifo(&p);
        p
    };
    let (data, json, png, gif) = (
        fifo("pipe.parquet"),
        fifo("pipe.json"),
        fifo("pipe.png"),
        fifo("pipe.gif"),
    );
    let runs: Vec<(Vec<&str>, &Path)> = vec![
        (
            vec![
                "collect",
                "--scenario",
                "halting-car",
                "--mode",
                "timid",
                "--episodes",
                "2",
                "--out",
                s(&data),
                "--quiet",
            ],
            &data,
        ),
        (
            vec![
                "eval",
                "--scenario",
                "halting-car",
                "--experts",
                "--methods",
                "aggressive,timid",
                "--episodes",
                "2",
                "--out",
                s(&json),
            ],
            &json,
        ),
        (vec!["render", "--out", s(&png)], &png),
        (
            vec![
                "run",
                "--scenario",
                "halting-car",
                "--policy",
                "timid",
                "--episodes",
                "1",
                "--render",
                s(&gif),
            ],
            &gif,
        ),
    ];
    for (args, fifo) in runs {
        let o = nearmiss(&args);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("FIFO"), "{args:?}: {}", stderr(&o));
        assert!(is_fifo(fifo), "{args:?} replaced the FIFO");
    }
    assert!(
        !dir.join("pipe.parquet.json").exists(),
        "no sidecar beside a refused output"
    );
    assert!(temp_files(&dir).is_empty(), "{:?}", temp_files(&dir));
}

/// Class 1: a symlink is written through (the link stays a link); a read-only file is refused
/// unless --force; a directory is refused.
#[test]
fn symlinks_are_followed_and_read_only_files_kept() {
    let dir = scratch("writers-link");
    std::fs::create_dir(dir.join("real")).unwrap();
    let link = dir.join("link.parquet");
    std::os::unix::fs::symlink("real/data.parquet", &link).unwrap();
    let o = collect("halting-car", "timid", "2", "1", &link);
    assert_exit(&o, 0);
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(dir.join("real/data.parquet").is_file());

    let ro = dir.join("results.json");
    std::fs::write(&ro, b"keep me").unwrap();
    let mut perms = std::fs::metadata(&ro).unwrap().permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&ro, perms).unwrap();
    let eval = |force: bool| {
        let mut args = vec![
            "eval",
            "--scenario",
            "halting-car",
            "--experts",
            "--methods",
            "timid",
            "--episodes",
            "2",
            "--out",
            s(&ro),
        ];
        if force {
            args.push("--force");
        }
        nearmiss(&args)
    };
    let o = eval(false);
    assert_exit(&o, 2);
    assert!(
        stderr(&o).contains("read-only") && stderr(&o).contains("--force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&ro).unwrap(), b"keep me");
    let o = eval(true);
    assert_exit(&o, 0);
    assert!(std::fs::read_to_string(&ro)
        .unwrap()
        .contains("\"methods\""));

    std::fs::create_dir(dir.join("a-dir.parquet")).unwrap();
    let o = collect("halting-car", "timid", "2", "1", &dir.join("a-dir.parquet"));
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("directory"), "{}", stderr(&o));
    // A missing directory is the user's to fix too.
    let o = collect(
        "halting-car",
        "timid",
        "2",
        "1",
        &dir.join("no/such/x.parquet"),
    );
    assert_exit(&o, 2);
    assert!(temp_files(&dir).is_empty());
}

/// Class 6: SIGINT and SIGTERM remove the temporary file being written and exit 128 + signal;
/// a stale temporary file of a killed writer is removed by the next run.
#[test]
fn signals_and_kills_leave_no_temporary_files() {
    let dir = scratch("writers-signal");
    for (signal, code) in [("TERM", 143), ("INT", 130)] {
        let out = dir.join(format!("big-{signal}.parquet"));
        let mut child = Command::new(bin())
            .args([
                "collect",
                "--scenario",
                "merge",
                "--mode",
                "aggressive",
                "--episodes",
                "5000000",
                "--out",
                s(&out),
                "--quiet",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        let start = Instant::now();
        while temp_files(&dir).is_empty() && start.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(
            !temp_files(&dir).is_empty(),
            "collect never started writing"
        );
        std::thread::sleep(Duration::from_millis(200));
        let ok = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(code), "SIG{signal}: {status:?}");
        assert!(
            temp_files(&dir).is_empty(),
            "SIG{signal} left {:?}",
            temp_files(&dir)
        );
        assert!(!out.exists());
    }
    // What a `kill -9` leaves (a temp file named by a process that no longer exists) goes on
    // the next write of the same file.
    let out = dir.join("data.parquet");
    let stale = dir.join(".data.parquet.nearmiss-4294967294-0.tmp");
    std::fs::write(&stale, vec![0u8; 4096]).unwrap();
    assert_exit(&collect("halting-car", "timid", "2", "1", &out), 0);
    assert!(!stale.exists());
    assert!(temp_files(&dir).is_empty());
}

fn train_il(epochs: &str, data: &[&Path], out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "train-il",
        "--scenario",
        "halting-car",
        "--out",
        s(out),
        "--epochs",
        epochs,
        "--samples-per-epoch",
        "2000",
        "--quiet",
    ];
    for d in data {
        args.extend(["--data", s(d)]);
    }
    args.extend(extra);
    nearmiss(&args)
}

/// Demonstrations of both modes and a model trained on them, for the resume tests.
fn trained(name: &str) -> (PathBuf, PathBuf, PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let a = dir.join("aggressive.parquet");
    let t = dir.join("timid.parquet");
    let t2 = dir.join("timid-2.parquet");
    assert_exit(&collect("halting-car", "aggressive", "60", "1", &a), 0);
    assert_exit(&collect("halting-car", "timid", "60", "1", &t), 0);
    assert_exit(&collect("halting-car", "timid", "60", "2", &t2), 0);
    let model = dir.join("coil");
    assert_exit(&train_il("2", &[&a, &t], &model, &[]), 0);

    (dir, a, t, t2, model)
}

/// Class 4: a resume with other data, or with the same files in another order, is refused and
/// says what differs; the same inputs resume.
#[test]
fn resume_refuses_other_or_reordered_data() {
    let (_dir, a, t, t2, model) = trained("writers-resume");
    for data in [[t.as_path(), a.as_path()], [a.as_path(), t2.as_path()]] {
        let o = train_il("3", &data, &model, &["--resume"]);
        assert_exit(&o, 2);
        assert!(stderr(&o).contains("other inputs"), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("data[0]") || stderr(&o).contains("data[1]"),
            "{}",
            stderr(&o)
        );
    }
    // The same inputs resume, and the resume clears what a killed run left half-written
    // (class 6).
    let stale = model.join("checkpoints/.weights-3.safetensors.nearmiss-4294967294-0.tmp");
    std::fs::write(&stale, b"half").unwrap();
    assert_exit(&train_il("3", &[&a, &t], &model, &["--resume"]), 0);
    assert!(!stale.exists());
}

/// Class 5: checkpoint weights that do not match the hash their metadata names (torn by a kill
/// between two writes, or corrupt) are refused.
#[test]
fn torn_or_corrupt_checkpoints_are_refused() {
    let (_dir, a, t, _t2, model) = trained("writers-torn");
    // A torn checkpoint: the weights its metadata names were replaced after it was written.
    let ck = model.join("checkpoints");
    let weights = std::fs::read_dir(&ck)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            // (Named weights-EPOCH.safetensors now, checkpoint.safetensors before.)
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.ends_with(".safetensors") && !name.contains("best")
        })
        .expect("the checkpoint's latest weights");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    std::fs::write(&weights, &bytes).unwrap();
    let o = train_il("4", &[&a, &t], &model, &["--resume"]);
    assert_exit(&o, 2);
    assert!(
        stderr(&o).contains("does not match the hash"),
        "{}",
        stderr(&o)
    );
}

/// Class 12: identical trainings give identical model files at any thread count (burn writes
/// its safetensors header in hash order).
#[test]
fn identical_trainings_give_identical_model_files() {
    let (dir, a, t, _t2, _model) = trained("writers-bytes");
    // Class 12: identical training, identical files (burn's header order is not).
    let mut files = Vec::new();
    for threads in ["1", "2", "2"] {
        let out = dir.join(format!("same-{}", files.len()));
        let o = Command::new(bin())
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "train-il",
                "--scenario",
                "halting-car",
                "--data",
                s(&a),
                "--data",
                s(&t),
                "--out",
                s(&out),
                "--epochs",
                "1",
                "--samples-per-epoch",
                "2000",
                "--quiet",
            ])
            .output()
            .unwrap();
        assert_exit(&o, 0);
        files.push(std::fs::read(out.join("model.safetensors")).unwrap());
    }
    assert!(
        files.windows(2).all(|w| w[0] == w[1]),
        "model.safetensors differs between identical trainings"
    );
}

/// Class 4: train-high-level resumed over other modes (the experts instead of a learned model, or
/// another model) is refused, naming what differs.
#[test]
fn train_hl_resume_refuses_other_modes() {
    let dir = scratch("writers-hl");
    let a = dir.join("aggressive.parquet");
    let t = dir.join("timid.parquet");
    assert_exit(&collect("halting-car", "aggressive", "60", "1", &a), 0);
    assert_exit(&collect("halting-car", "timid", "60", "1", &t), 0);
    let model = dir.join("coil");
    assert_exit(&train_il("2", &[&a, &t], &model, &[]), 0);
    let hl = dir.join("hreil");
    let train_hl = |modes: &[&str], extra: &[&str]| {
        let timesteps = if extra.contains(&"--resume") {
            "8192"
        } else {
            "4096"
        };
        let mut args = vec![
            "train-high-level",
            "--scenario",
            "halting-car",
            "--out",
            s(&hl),
            "--timesteps",
            timesteps,
            "--num-envs",
            "4",
            "--num-steps",
            "64",
            "--quiet",
        ];
        args.extend(modes);
        args.extend(extra);
        nearmiss(&args)
    };
    assert_exit(&train_hl(&["--low-level", s(&model)], &[]), 0);
    let o = train_hl(&["--experts"], &["--resume"]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("modes: was learned"), "{}", stderr(&o));
    assert_exit(&train_hl(&["--low-level", s(&model)], &["--resume"]), 0);
}
