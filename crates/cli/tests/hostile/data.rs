//! Hostile-input tests: data (issue 16) — demonstrations that are corrupt or hold values the
//! scenario does not allow, and training data that would give a model card nothing can load.

use crate::common::{assert_exit, nearmiss, scratch, stderr, stdout};
use std::path::{Path, PathBuf};

/// Collects `episodes` episodes of halting-car's `mode` into `dir/MODE.parquet`.
fn collect(dir: &Path, mode: &str, episodes: u32) -> PathBuf {
    let out = dir.join(format!("{mode}.parquet"));
    let o = nearmiss(&[
        "collect",
        "--scenario",
        "halting-car",
        "--mode",
        mode,
        "--episodes",
        &episodes.to_string(),
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_exit(&o, 0);
    out
}

/// `train-il` on halting-car with a tiny network, one short epoch.
fn train_il(data: &[&Path], out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["train-il", "--scenario", "halting-car"];
    for d in data {
        args.extend(["--data", d.to_str().unwrap()]);
    }
    args.extend([
        "--out",
        out.to_str().unwrap(),
        "--epochs",
        "1",
        "--samples-per-epoch",
        "500",
        "--trunk-hidden",
        "8",
        "--branch-hidden",
        "8",
        "--quiet",
    ]);
    args.extend(extra);
    nearmiss(&args)
}

// ---- Class 2: every card train-il writes loads, or it refuses before training. ----

/// One mode's data only: the other branch would stay untrained (the landed main trained it
/// anyway and wrote a card with `null` for that branch).
#[test]
fn train_il_refuses_data_of_one_mode_only() {
    let dir = scratch("data-one-mode");
    let agg = collect(&dir, "aggressive", 20);
    let out = dir.join("coil");
    let o = train_il(&[&agg], &out, &[]);
    assert_exit(&o, 2);
    let e = stderr(&o);
    assert!(
        e.contains("no demonstrations of mode timid") && e.contains("--mode timid"),
        "{e}"
    );
    assert!(!out.join("model.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Too few episodes for a validation split: refused, saying how many are needed.
#[test]
fn train_il_refuses_too_few_episodes_and_says_how_many() {
    let dir = scratch("data-few-episodes");
    let (agg, tim) = (collect(&dir, "aggressive", 5), collect(&dir, "timid", 5));
    let out = dir.join("coil");
    let o = train_il(&[&agg, &tim], &out, &[]);
    assert_exit(&o, 2);
    let e = stderr(&o);
    assert!(
        e.contains("has 5 episodes") && e.contains("at least 10 episodes"),
        "{e}"
    );
    assert!(!out.join("model.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// 20 episodes per mode with seed 0: the landed main's split held out no timid episode,
/// printed `validation L1 timid NaN` and wrote a card that `run --policy mode:…` refused.
#[test]
fn train_il_with_few_episodes_writes_a_card_that_loads() {
    let dir = scratch("data-card-loads");
    let (agg, tim) = (collect(&dir, "aggressive", 20), collect(&dir, "timid", 20));
    let out = dir.join("coil");
    let o = train_il(&[&agg, &tim], &out, &["--seed", "0"]);
    assert_exit(&o, 0);
    assert!(!stdout(&o).contains("NaN"), "{}", stdout(&o));
    for mode in ["aggressive", "timid"] {
        let policy = format!("mode:{}:{mode}", out.display());
        let o = nearmiss(&[
            "run",
            "--scenario",
            "halting-car",
            "--policy",
            &policy,
            "--episodes",
            "2",
        ]);
        assert_exit(&o, 0);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---- Class 7: corruption and bad values. ----

/// Bytes flipped inside the data pages: the sidecar's SHA-256 no longer matches. (The landed
/// main decoded some of these and trained on the garbage.)
#[test]
fn flipped_bytes_in_the_data_are_refused() {
    let dir = scratch("data-flipped");
    let (agg, tim) = (collect(&dir, "aggressive", 20), collect(&dir, "timid", 20));
    let original = std::fs::read(&tim).unwrap();
    let out = dir.join("coil");
    let mut accepted = Vec::new();
    // Spread over the data pages (after the 4-byte magic, before the footer).
    for k in 1..=6 {
        let at = original.len() * k / 16;
        let mut bytes = original.clone();
        bytes[at] ^= 0x10;
        std::fs::write(&tim, &bytes).unwrap();
        let o = train_il(&[&agg, &tim], &out, &[]);
        if o.status.code() != Some(2) || !stderr(&o).contains("does not match its sidecar") {
            accepted.push((at, o.status.code(), stderr(&o)));
        }
    }
    assert!(accepted.is_empty(), "not refused as corrupt: {accepted:?}");
    std::fs::write(&tim, &original).unwrap();
    assert_exit(&train_il(&[&agg, &tim], &out, &[]), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rewrites the data file `path` with `edit` applied to its record batches, keeping its
/// embedded sidecar and updating the checksum in the sidecar file: a consistent file with
/// crafted values, which only the value checks can refuse.
fn craft(path: &Path, edit: impl Fn(&str, usize, &mut f32)) {
    use arrow_array::{Array, ArrayRef, Float32Array, RecordBatch};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use parquet::arrow::ArrowWriter;
    use std::sync::Arc;
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .cloned()
        .unwrap_or_default();
    let schema = builder.schema().clone();
    let batches: Vec<RecordBatch> = builder.build().unwrap().map(|b| b.unwrap()).collect();
    let tmp = path.with_extension("crafted");
    let mut w =
        ArrowWriter::try_new(std::fs::File::create(&tmp).unwrap(), schema.clone(), None).unwrap();
    let mut row0 = 0;
    for b in &batches {
        let cols: Vec<ArrayRef> = b
            .columns()
            .iter()
            .zip(schema.fields())
            .map(|(c, f)| match c.as_any().downcast_ref::<Float32Array>() {
                Some(a) => {
                    let mut v: Vec<f32> = a.values().to_vec();
                    for (r, x) in v.iter_mut().enumerate() {
                        edit(f.name(), row0 + r, x);
                    }
                    Arc::new(Float32Array::from(v)) as ArrayRef
                }
                None => Arc::clone(c),
            })
            .collect();
        w.write(&RecordBatch::try_new(schema.clone(), cols).unwrap())
            .unwrap();
        row0 += b.num_rows();
    }
    for k in kv.into_iter().filter(|k| k.key == "nearmiss.demos") {
        w.append_key_value_metadata(k);
    }
    w.close().unwrap();
    std::fs::rename(&tmp, path).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let side = nearmiss_demos::sidecar_path(path);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    use sha2::Digest;
    // (Older sidecars have no checksum: then the crafted file is simply accepted by them.)
    if v.get("data").is_some() {
        v["data"] = serde_json::json!({
            "bytes": bytes.len(),
            "sha256": nearmiss_demos::sha256_hex(&sha2::Sha256::digest(&bytes)),
        });
    }
    std::fs::write(&side, v.to_string()).unwrap();
}

/// Steering of 5 rad (bounds ±0.5) or 3e38, and a NaN observation, are refused on read with
/// the file, column and row. (The landed main trained on the first two and blamed the NaN
/// on the learning rate.)
#[test]
fn values_outside_the_scenario_are_refused_with_file_column_and_row() {
    let dir = scratch("data-values");
    let agg = collect(&dir, "aggressive", 20);
    let tim = collect(&dir, "timid", 20);
    let original = (
        std::fs::read(&tim).unwrap(),
        std::fs::read(nearmiss_demos::sidecar_path(&tim)).unwrap(),
    );
    let out = dir.join("coil");
    let cases: [(&str, usize, f32, &str); 4] = [
        ("steer", 7, 5.0, "column steer, row 7"),
        ("steer", 30, 3e38, "column steer, row 30"),
        ("accel", 3, f32::NAN, "column accel, row 3"),
        ("ego.y", 12, f32::NAN, "column ego.y, row 12"),
    ];
    for (column, row, value, expected) in cases {
        std::fs::write(&tim, &original.0).unwrap();
        std::fs::write(nearmiss_demos::sidecar_path(&tim), &original.1).unwrap();
        craft(&tim, |c, r, x| {
            if c == column && r == row {
                *x = value;
            }
        });
        let o = train_il(&[&agg, &tim], &out, &[]);
        assert_exit(&o, 2);
        let e = stderr(&o);
        assert!(
            e.contains("timid.parquet") && e.contains(expected),
            "{column}={value}: {e}"
        );
        if column == "steer" {
            assert!(
                e.contains("outside the scenario's bounds [-0.5, 0.5]"),
                "{e}"
            );
        }
        assert!(!out.join("model.json").exists());
    }
    // The crafting itself keeps a file readable: unchanged values train.
    std::fs::write(&tim, &original.0).unwrap();
    std::fs::write(nearmiss_demos::sidecar_path(&tim), &original.1).unwrap();
    craft(&tim, |_, _, _| {});
    assert_exit(&train_il(&[&agg, &tim], &out, &[]), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A sidecar of the old format (version 1, no checksum): its data cannot be verified, so it is
/// refused with a message to re-collect. (The landed main, which wrote such sidecars, read it.)
#[test]
fn an_old_sidecar_without_a_checksum_is_refused_with_what_to_do() {
    let dir = scratch("data-old-sidecar");
    let (agg, tim) = (collect(&dir, "aggressive", 20), collect(&dir, "timid", 20));
    let side = nearmiss_demos::sidecar_path(&tim);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    v["format_version"] = 1.into();
    v.as_object_mut().unwrap().remove("data");
    std::fs::write(&side, v.to_string()).unwrap();
    let out = dir.join("coil");
    let o = train_il(&[&agg, &tim], &out, &[]);
    assert_exit(&o, 2);
    let e = stderr(&o);
    assert!(
        e.contains("timid.parquet.json")
            && e.contains("format version 1")
            && e.contains("re-collect"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
