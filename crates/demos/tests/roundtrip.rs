//! Collection to Parquet and back: contents, determinism across thread counts, atomicity, and
//! the reader's refusal of damaged or mismatched files.

use nearmiss_demos::{collect, read_demos, sidecar_path, CollectConfig, DemosError, Sidecar};
use nearmiss_scenarios::{run_episodes, Scenario, SettingChoice};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A fresh directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nearmiss-demos-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scenario(name: &str) -> Arc<Scenario> {
    Arc::new(Scenario::builtin(name).unwrap().unwrap())
}

fn collect_quietly(
    s: &Arc<Scenario>,
    c: &CollectConfig,
    out: &Path,
) -> nearmiss_demos::CollectSummary {
    collect(s, c, None, out, &|_| {}).unwrap_or_else(|e| panic!("{e}"))
}

/// Files in `d` other than the ones named.
fn others(d: &Path, names: &[&str]) -> Vec<String> {
    std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !names.contains(&n.as_str()))
        .collect()
}

#[test]
fn round_trip_of_halting_car_aggressive() {
    let d = dir("roundtrip");
    let s = scenario("halting-car");
    let out = d.join("aggressive.parquet");
    let config = CollectConfig::new(0, 3, 50);
    let done = std::sync::atomic::AtomicU64::new(0);
    let summary = collect(&s, &config, None, &out, &|n| {
        done.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.into_inner(), 50);
    assert_eq!(summary.bytes, std::fs::metadata(&out).unwrap().len());
    assert_eq!(summary.sidecar_path, d.join("aggressive.parquet.json"));
    assert!(others(&d, &["aggressive.parquet", "aggressive.parquet.json"]).is_empty());

    let demos = read_demos(&out).unwrap();
    let episodes = run_episodes(&s, || s.expert(0), SettingChoice::Mixed, 3, 50).unwrap();
    let steps: u64 = episodes.iter().map(|e| e.steps as u64).sum();
    assert_eq!(demos.rows() as u64, steps);
    assert_eq!(demos.sidecar.rows, steps);
    assert_eq!(demos.sidecar.episodes, 50);
    assert_eq!(demos.sidecar.mode, "aggressive");
    assert_eq!(demos.sidecar.scenario.name, "halting-car");
    assert_eq!(demos.sidecar.scenario.origin, "builtin:halting-car");
    assert_eq!(demos.sidecar.nearmiss_version, env!("CARGO_PKG_VERSION"));
    let components = ["ego.y", "ego.vy", "ado.visible", "ado.y", "ado.vy"];
    assert_eq!(demos.sidecar.observation.components, components);
    assert_eq!(demos.obs_dim(), 5);
    let mut columns = vec!["episode", "step", "t", "setting"];
    columns.extend(components);
    columns.extend([
        "steer",
        "accel",
        "mode",
        "mode_index",
        "reward",
        "terminated",
        "truncated",
        "collision",
        "destination",
    ]);
    assert_eq!(demos.sidecar.columns, columns);
    assert_eq!(demos.observations.len(), demos.rows() * 5);

    // Per-episode lengths match `run_episodes`.
    for e in &episodes {
        let n = demos.episode.iter().filter(|&&x| x == e.episode).count();
        assert_eq!(n as u32, e.steps, "episode {}", e.episode);
    }
    // Actions within the scenario's bounds.
    let b = s.spec.action;
    for r in 0..demos.rows() {
        let [steer, accel] = demos.action(r);
        assert!(
            (b.steering.lo as f32..=b.steering.hi as f32).contains(&steer),
            "row {r}: steer {steer}"
        );
        assert!(
            (b.acceleration.lo as f32..=b.acceleration.hi as f32).contains(&accel),
            "row {r}: accel {accel}"
        );
    }
    assert_eq!(demos.sidecar.action.low, [b.steering.lo, b.acceleration.lo]);
    assert!(demos.mode_index.iter().all(|&m| m == 0));
    // `ado.visible` is a 0/1 flag, and the ego moves north.
    assert!((0..demos.rows()).all(|r| matches!(demos.observation(r)[2], 0.0 | 1.0)));
    assert!(demos.observation(1)[0] > demos.observation(0)[0]);

    // The sidecar on disk is the one returned, and it is pretty JSON.
    let text = std::fs::read_to_string(sidecar_path(&out)).unwrap();
    let on_disk: Sidecar = serde_json::from_str(&text).unwrap();
    assert_eq!(on_disk, summary.sidecar);
    assert!(text.contains("\n  \"scenario\""));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn same_bytes_for_one_and_two_threads() {
    let d = dir("threads");
    let s = scenario("halting-car");
    // Several chunks (row groups) and a partial last group.
    let config = CollectConfig {
        chunk_episodes: 128,
        setting: SettingChoice::Mixed,
        ..CollectConfig::new(1, 42, 300)
    };
    let run = |threads: usize, name: &str| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = d.join(name);
        pool.install(|| collect_quietly(&s, &config, &out));
        (
            std::fs::read(&out).unwrap(),
            std::fs::read(sidecar_path(&out)).unwrap(),
        )
    };
    let one = run(1, "one.parquet");
    let two = run(2, "two.parquet");
    let two_again = run(2, "two-again.parquet");
    assert!(
        one.0 == two.0,
        "the data files differ between 1 and 2 threads"
    );
    assert_eq!(one.1, two.1);
    assert!(two.0 == two_again.0);
    // And a different seed gives different data.
    let other = collect_quietly(
        &s,
        &CollectConfig {
            seed: 43,
            ..config.clone()
        },
        &d.join("other.parquet"),
    );
    assert!(std::fs::read(&other.data_path).unwrap() != one.0);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_scenario_and_mode_round_trips() {
    let d = dir("all");
    for (name, _) in nearmiss_scenarios::BUILTIN {
        let s = scenario(name);
        for mode in 0..s.mode_count() {
            let out = d.join(format!("{name}-{mode}.parquet"));
            let c = CollectConfig {
                setting: SettingChoice::Difficult,
                ..CollectConfig::new(mode, 1, 20)
            };
            let summary = collect_quietly(&s, &c, &out);
            let demos = read_demos(&out).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(demos.rows() as u64, summary.sidecar.rows);
            assert_eq!(demos.obs_dim(), s.component_names().len());
            assert_eq!(demos.sidecar.setting, "difficult");
            assert!(demos.mode_index.iter().all(|&m| m as usize == mode));
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Collects a small file into a fresh directory; returns the directory and the file.
fn small_file(name: &str) -> (PathBuf, PathBuf) {
    let d = dir(name);
    let out = d.join("demos.parquet");
    collect_quietly(
        &scenario("halting-car"),
        &CollectConfig::new(0, 9, 30),
        &out,
    );
    (d, out)
}

#[test]
fn reader_refuses_a_truncated_file() {
    let (d, out) = small_file("truncated");
    let bytes = std::fs::read(&out).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 3, 5, 0] {
        std::fs::write(&out, &bytes[..keep]).unwrap();
        let e = read_demos(&out).unwrap_err();
        assert!(matches!(e, DemosError::Mismatch { .. }), "kept {keep}: {e}");
        let msg = e.to_string();
        assert!(
            msg.contains("demos.parquet")
                && msg.contains(&format!("the file has {keep} bytes"))
                && msg.contains("truncated or corrupt"),
            "{msg}"
        );
    }
    // Without the sidecar's checksum in the way, the Parquet reader refuses it too.
    let mut sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sidecar_path(&out)).unwrap()).unwrap();
    let keep = bytes.len() / 2;
    std::fs::write(&out, &bytes[..keep]).unwrap();
    sidecar["data"]["bytes"] = keep.into();
    sidecar["data"]["sha256"] = sha256(&bytes[..keep]).into();
    std::fs::write(sidecar_path(&out), sidecar.to_string()).unwrap();
    let e = read_demos(&out).unwrap_err();
    assert!(matches!(e, DemosError::Parquet { .. }), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

fn sha256(bytes: &[u8]) -> String {
    use sha2::Digest;
    nearmiss_demos::sha256_hex(&sha2::Sha256::digest(bytes))
}

fn edit_sidecar(out: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let p = sidecar_path(out);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn reader_refuses_a_sidecar_whose_layout_differs() {
    let (d, out) = small_file("layout");
    let original = std::fs::read(sidecar_path(&out)).unwrap();
    // A component renamed consistently in the layout and the column list.
    edit_sidecar(&out, |v| {
        v["observation"]["components"][0] = "ego.x".into();
        v["observation"]["columns"][0] = "ego.x".into();
        v["columns"][4] = "ego.x".into();
    });
    let e = read_demos(&out).unwrap_err();
    assert!(matches!(e, DemosError::Mismatch { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("does not match its sidecar") && msg.contains("the file's columns are"),
        "{msg}"
    );
    assert!(
        msg.contains("ego.x") && msg.contains("demos.parquet"),
        "{msg}"
    );

    // Only the component list changed: the sidecar contradicts itself.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    edit_sidecar(&out, |v| v["observation"]["components"][3] = "ado.x".into());
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("do not name the components"), "{e}");

    // Components reordered.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    edit_sidecar(&out, |v| {
        let c = v["observation"]["components"].as_array_mut().unwrap();
        c.swap(0, 1);
        let c = v["observation"]["columns"].as_array_mut().unwrap();
        c.swap(0, 1);
    });
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("the file's columns are"), "{e}");

    // Row count changed.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    edit_sidecar(&out, |v| {
        v["rows"] = (v["rows"].as_u64().unwrap() + 1).into()
    });
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("rows, the sidecar says"), "{e}");

    // The untouched sidecar reads.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    read_demos(&out).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn reader_refuses_another_files_sidecar() {
    let (d, out) = small_file("foreign");
    let other = d.join("other.parquet");
    collect_quietly(
        &scenario("halting-car"),
        &CollectConfig::new(0, 10, 30),
        &other,
    );
    let original = std::fs::read(sidecar_path(&out)).unwrap();
    let original_data = std::fs::read(&out).unwrap();
    std::fs::copy(sidecar_path(&other), sidecar_path(&out)).unwrap();
    let e = read_demos(&out).unwrap_err();
    assert!(matches!(e, DemosError::Mismatch { .. }), "{e}");
    // (Same size, other bytes: the SHA-256 tells them apart.)
    assert!(
        e.to_string().contains("SHA-256") || e.to_string().contains("bytes"),
        "{e}"
    );
    // A torn pair (new data beside the old sidecar, as a kill between the two renames
    // would leave): refused the same way.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    std::fs::copy(&other, &out).unwrap();
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("does not match its sidecar"), "{e}");
    std::fs::write(&out, &original_data).unwrap();
    // Same layout and row count, another seed: caught by the copy embedded in the file.
    std::fs::write(sidecar_path(&out), &original).unwrap();
    edit_sidecar(&out, |v| v["seed"] = 10.into());
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("describes other data"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn reader_refuses_missing_unreadable_and_future_sidecars() {
    let (d, out) = small_file("sidecars");
    let p = sidecar_path(&out);
    let original = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).unwrap();
    assert!(matches!(
        read_demos(&out).unwrap_err(),
        DemosError::MissingSidecar { .. }
    ));
    std::fs::write(&p, b"{ not json").unwrap();
    assert!(matches!(
        read_demos(&out).unwrap_err(),
        DemosError::BadSidecar { .. }
    ));
    std::fs::write(&p, &original).unwrap();
    edit_sidecar(&out, |v| v["format_version"] = 99.into());
    let e = read_demos(&out).unwrap_err();
    assert!(
        matches!(e, DemosError::UnsupportedFormat { version: 99, .. }),
        "{e}"
    );
    // A sidecar of format version 1 (before the checksum): refused, saying to re-collect.
    std::fs::write(&p, &original).unwrap();
    edit_sidecar(&out, |v| {
        v["format_version"] = 1.into();
        v.as_object_mut().unwrap().remove("data");
    });
    let e = read_demos(&out).unwrap_err();
    assert!(matches!(e, DemosError::Unverifiable { .. }), "{e}");
    assert!(e.to_string().contains("re-collect"), "{e}");
    // Version 2 without its checksum.
    std::fs::write(&p, &original).unwrap();
    edit_sidecar(&out, |v| {
        v.as_object_mut().unwrap().remove("data");
    });
    let e = read_demos(&out).unwrap_err();
    assert!(e.to_string().contains("records no checksum"), "{e}");
    std::fs::write(&p, &original).unwrap();
    edit_sidecar(&out, |v| v["surprise"] = 1.into());
    assert!(matches!(
        read_demos(&out).unwrap_err(),
        DemosError::BadSidecar { .. }
    ));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_failed_collection_leaves_the_old_files_and_no_temporaries() {
    let (d, out) = small_file("atomic");
    let before = (
        std::fs::read(&out).unwrap(),
        std::fs::read(sidecar_path(&out)).unwrap(),
    );
    let s = scenario("halting-car");
    let c = CollectConfig {
        chunk_episodes: 64,
        ..CollectConfig::new(1, 1, 1000)
    };
    let failed = std::panic::catch_unwind(|| {
        let calls = std::sync::atomic::AtomicU32::new(0);
        collect(&s, &c, None, &out, &|_| {
            if calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed) == 5 {
                panic!("interrupted");
            }
        })
    });
    assert!(failed.is_err());
    assert_eq!(std::fs::read(&out).unwrap(), before.0);
    assert_eq!(std::fs::read(sidecar_path(&out)).unwrap(), before.1);
    assert_eq!(
        others(&d, &["demos.parquet", "demos.parquet.json"]),
        Vec::<String>::new()
    );

    // A missing directory is the user's error and creates nothing.
    let e = collect(&s, &c, None, &d.join("no/such/dir/x.parquet"), &|_| {}).unwrap_err();
    assert!(matches!(e, DemosError::Write(_)), "{e}");
    assert!(e.to_string().contains("no/such/dir"), "{e}");
    // A directory as the target is refused up front.
    let e = collect(&s, &c, None, &d, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("is a directory"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_component_named_like_a_fixed_column_is_prefixed() {
    let d = dir("clash");
    let (_, source) = nearmiss_scenarios::BUILTIN
        .iter()
        .find(|(n, _)| *n == "halting-car")
        .unwrap();
    let old = r#"components = ["ego.y", "ego.vy", "ado.visible", "ado.y", "ado.vy"]"#;
    assert!(
        source.contains(old),
        "the halting-car observation line changed; update this test"
    );
    let source = source.replace(
        old,
        r#"components = ["t", "ego.y", "ego.vy", "ado.visible", "ado.y", "ado.vy"]"#,
    );
    let s = Arc::new(Scenario::from_source(&source, "test:halting-car-with-t").unwrap());
    let out = d.join("t.parquet");
    collect_quietly(&s, &CollectConfig::new(0, 2, 5), &out);
    let demos = read_demos(&out).unwrap();
    assert_eq!(demos.sidecar.observation.components[0], "t");
    assert_eq!(demos.sidecar.observation.columns[0], "obs.t");
    assert_eq!(demos.sidecar.columns[4], "obs.t");
    assert_eq!(demos.sidecar.scenario.origin, "test:halting-car-with-t");
    let dt = s.spec.dt.get() as f32;
    for r in 0..demos.rows() {
        assert!((demos.observation(r)[0] - demos.step[r] as f32 * dt).abs() < 1e-4);
    }
    std::fs::remove_dir_all(&d).unwrap();
}
