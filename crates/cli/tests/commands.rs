//! The scenario commands end to end: JSON contracts, user errors (exit 2), outputs on disk.

mod common;
use common::{nearmiss, stderr};

#[test]
fn run_json_has_the_metrics() {
    let o = nearmiss(&[
        "run",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--episodes",
        "50",
        "--seed",
        "3",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "episodes",
        "reward_mean",
        "reward_ci95",
        "collision_rate",
        "success_rate",
        "completion_time_mean",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["episodes"], 50);
    // Same seed, same numbers.
    let again = nearmiss(&[
        "run",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--episodes",
        "50",
        "--seed",
        "3",
        "--json",
    ]);
    assert_eq!(o.stdout, again.stdout);
}

#[test]
fn user_errors_exit_2_with_a_message() {
    let o = nearmiss(&["run", "--scenario", "halting-car", "--policy", "bold"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("aggressive, timid"), "{}", stderr(&o));
    let o = nearmiss(&["run", "--scenario", "highway", "--policy", "timid"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("built-ins"), "{}", stderr(&o));
    let dir = std::env::temp_dir().join(format!("nearmiss-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("d.parquet");
    let o = nearmiss(&[
        "collect",
        "--scenario",
        "merge",
        "--mode",
        "normal",
        "--episodes",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    // A scenario file with a bad value: file and line in the message.
    let shown = nearmiss(&["scenarios", "show", "merge"]);
    let text = String::from_utf8(shown.stdout)
        .unwrap()
        .replace("horizon = 40.0", "horizon = \"long\"");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, text).unwrap();
    let o = nearmiss(&[
        "run",
        "--scenario",
        bad.to_str().unwrap(),
        "--policy",
        "timid",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("bad.toml:") && !stderr(&o).contains("panicked"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn shown_scenarios_load_back_and_collect_writes_both_files() {
    let dir = std::env::temp_dir().join(format!("nearmiss-cli-show-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shown = nearmiss(&["scenarios", "show", "wrong-direction"]);
    let copy = dir.join("mine.toml");
    std::fs::write(&copy, &shown.stdout).unwrap();
    let out = dir.join("demos.parquet");
    let o = nearmiss(&[
        "collect",
        "--scenario",
        copy.to_str().unwrap(),
        "--mode",
        "aggressive",
        "--episodes",
        "20",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.exists());
    assert!(dir.join("demos.parquet.json").exists());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_a_scenario_episode() {
    let dir = std::env::temp_dir().join(format!("nearmiss-cli-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("turn.png");
    let o = nearmiss(&[
        "render",
        "--scenario",
        "unprotected-turn",
        "--steps",
        "30",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_il_then_drive_with_a_learned_mode() {
    let dir = std::env::temp_dir().join(format!("nearmiss-cli-il-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |f: &str| dir.join(f).to_str().unwrap().to_string();
    for m in ["aggressive", "timid"] {
        let o = nearmiss(&[
            "collect",
            "--scenario",
            "halting-car",
            "--mode",
            m,
            "--episodes",
            "60",
            "--seed",
            "1",
            "--out",
            &path(&format!("{m}.parquet")),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = nearmiss(&[
        "train-il",
        "--scenario",
        "halting-car",
        "--data",
        &path("aggressive.parquet"),
        "--data",
        &path("timid.parquet"),
        "--out",
        &path("coil"),
        "--epochs",
        "2",
        "--samples-per-epoch",
        "5000",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("validation L1 timid"));
    let policy = format!("mode:{}:timid", path("coil"));
    let o = nearmiss(&[
        "run",
        "--scenario",
        "halting-car",
        "--policy",
        &policy,
        "--episodes",
        "20",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The model belongs to halting-car: another scenario refuses it (exit 2, says why).
    let o = nearmiss(&[
        "run",
        "--scenario",
        "merge",
        "--policy",
        &policy,
        "--episodes",
        "5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("trained for scenario"),
        "{}",
        stderr(&o)
    );
    // Demonstrations of the wrong scenario are refused too.
    let o = nearmiss(&[
        "train-il",
        "--scenario",
        "merge",
        "--data",
        &path("timid.parquet"),
        "--out",
        &path("x"),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_il_reads_camera_demonstrations_by_their_state_columns() {
    let dir = common::scratch("il-camera");
    let path = |f: &str| dir.join(f).to_str().unwrap().to_string();
    for m in ["aggressive", "timid"] {
        let o = nearmiss(&[
            "collect",
            "--scenario",
            "cross-traffic-camera",
            "--mode",
            m,
            "--episodes",
            "24",
            "--seed",
            "2",
            "--out",
            &path(&format!("{m}.parquet")),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let side: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path("timid.parquet.json")).unwrap()).unwrap();
    assert_eq!(side["format_version"], 3);
    assert_eq!(side["cameras"][0]["name"], "front");
    assert_eq!(side["cameras"][0]["shape"], serde_json::json!([84, 84, 1]));
    let o = nearmiss(&[
        "train-il",
        "--scenario",
        "cross-traffic-camera",
        "--data",
        &path("aggressive.parquet"),
        "--data",
        &path("timid.parquet"),
        "--out",
        &path("coil"),
        "--epochs",
        "1",
        "--samples-per-epoch",
        "2000",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The camera network checkpoints every epoch; a resume continues, on the same data only.
    let camera = |epochs: &str, data: [&str; 2], resume: bool| {
        let mut args = vec![
            "train-il".to_string(),
            "--camera".into(),
            "--scenario".into(),
            "cross-traffic-camera".into(),
            "--out".into(),
            path("camera"),
            "--epochs".into(),
            epochs.into(),
            "--samples-per-epoch".into(),
            "500".into(),
            "--patience".into(),
            "10".into(),
            "--quiet".into(),
        ];
        for d in data {
            args.extend(["--data".into(), path(d)]);
        }
        if resume {
            args.push("--resume".into());
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        nearmiss(&args)
    };
    let both = ["aggressive.parquet", "timid.parquet"];
    let o = camera("1", both, false);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("camera/checkpoints/checkpoint.json").exists());
    let o = camera("2", both, true);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.join("camera/training.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "a header and epochs 1–2:\n{csv}");
    let o = camera("3", ["timid.parquet", "aggressive.parquet"], true);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("data[0]"), "{}", stderr(&o));
    // The same data for the scenario without cameras: another scenario, refused (exit 2).
    let o = nearmiss(&[
        "train-il",
        "--scenario",
        "cross-traffic",
        "--data",
        &path("timid.parquet"),
        "--out",
        &path("x"),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The high-level policy's command has one name; `train-hl`, its name before, still works.
#[test]
fn train_high_level_keeps_its_old_name_as_an_alias() {
    let new = nearmiss(&["train-high-level", "--help"]);
    assert!(new.status.success(), "{}", stderr(&new));
    let old = nearmiss(&["train-hl", "--help"]);
    assert!(old.status.success(), "{}", stderr(&old));
    assert_eq!(new.stdout, old.stdout);
    let top = nearmiss(&["--help"]);
    let text = String::from_utf8_lossy(&top.stdout);
    assert!(text.contains("train-high-level"), "{text}");
}
