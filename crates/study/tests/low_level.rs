//! Learned modes end to end: demonstrations → training → model directory → loading (with its
//! refusals) → driving.

use nearmiss_demos::{collect, CollectConfig};
use nearmiss_hreil::{resolve, LowLevelModel};
use nearmiss_learn::TrainConfig;
use nearmiss_scenarios::{run_episodes, Scenario, SettingChoice};
use nearmiss_study::imitation::train_low_level;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn scenario(name: &str) -> Arc<Scenario> {
    Arc::new(Scenario::builtin(name).unwrap().unwrap())
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nearmiss-hreil-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn demos(s: &Arc<Scenario>, dir: &Path, episodes: u64) -> Vec<PathBuf> {
    (0..s.mode_count())
        .map(|m| {
            let path = dir.join(format!("{m}.parquet"));
            collect(s, &CollectConfig::new(m, 1, episodes), None, &path, &|_| {}).unwrap();
            path
        })
        .collect()
}

fn quick() -> TrainConfig {
    TrainConfig {
        max_epochs: 2,
        samples_per_epoch: 20_000,
        trunk_hidden: 32,
        branch_hidden: 16,
        ..Default::default()
    }
}

#[test]
fn trains_saves_loads_and_drives() {
    let s = scenario("halting-car");
    let dir = tmp("drive");
    let data = demos(&s, &dir, 100);
    let out = dir.join("coil");
    let summary = train_low_level(&s, &data, &out, false, &quick(), false, |_| {}).unwrap();
    assert_eq!(summary.card.branches, ["aggressive", "timid"]);
    assert_eq!(summary.card.data.len(), 2);
    for f in [
        "model.safetensors",
        "model.json",
        "training.csv",
        "checkpoints/checkpoint.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("training.csv")).unwrap();
    assert!(csv.starts_with(
        "epoch,train_loss,validation_loss,validation_l1_aggressive,validation_l1_timid"
    ));
    let model = LowLevelModel::load(&out, &s).unwrap();
    assert!(model.policy("timid").is_some() && model.policy("il").is_none());
    // It drives: every episode ends one way or another, actions inside the bounds.
    let source = resolve(&s, &format!("mode:{}:aggressive", out.display())).unwrap();
    let eps = run_episodes(&s, || source.make(), SettingChoice::Mixed, 0, 50).unwrap();
    assert_eq!(eps.len(), 50);
    let plain = dir.join("il");
    let card = train_low_level(&s, &data, &plain, true, &quick(), false, |_| {})
        .unwrap()
        .card;
    assert_eq!(card.kind, "plain");
    assert!(resolve(&s, &format!("il:{}", plain.display())).is_ok());
    assert!(resolve(&s, &format!("mode:{}:normal", out.display())).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn mismatched_or_corrupt_models_are_refused() {
    let s = scenario("halting-car");
    let dir = tmp("refuse");
    let data = demos(&s, &dir, 40);
    let out = dir.join("coil");
    train_low_level(&s, &data, &out, false, &quick(), false, |_| {}).unwrap();
    // Another scenario.
    let e = LowLevelModel::load(&out, &scenario("merge"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("trained for scenario \"halting-car\""), "{e}");
    // Another observation layout (a user's edited copy of the scenario).
    let edited = s.source.replace(
        "components = [\"ego.y\", \"ego.vy\"",
        "components = [\"ego.vy\", \"ego.y\"",
    );
    let other = Scenario::from_source(&edited, "edited.toml").unwrap();
    let e = LowLevelModel::load(&out, &other).unwrap_err().to_string();
    assert!(e.contains("observation layout"), "{e}");
    // Corrupt weights.
    let w = out.join("model.safetensors");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    // (The card names its weights' SHA-256, so truncated weights are caught by the hash.)
    let e = LowLevelModel::load(&out, &s).unwrap_err().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("does not match the SHA-256"),
        "{e}"
    );
    std::fs::write(&w, &bytes).unwrap();
    assert!(LowLevelModel::load(&out, &s).is_ok());
    // A card that is not JSON, or of another format.
    let card = out.join("model.json");
    let text = std::fs::read_to_string(&card).unwrap();
    std::fs::write(&card, &text[..text.len() / 3]).unwrap();
    assert!(LowLevelModel::load(&out, &s)
        .unwrap_err()
        .to_string()
        .contains("not a model card"));
    std::fs::write(
        &card,
        text.replace("nearmiss-low-level-1", "nearmiss-low-level-9"),
    )
    .unwrap();
    assert!(LowLevelModel::load(&out, &s)
        .unwrap_err()
        .to_string()
        .contains("unknown model format"));
    // Demonstrations of another scenario are refused for training.
    let e = train_low_level(
        &scenario("merge"),
        &data,
        &dir.join("x"),
        false,
        &quick(),
        false,
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("demonstrations of scenario \"halting-car\""),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn keyframes_mark_each_episodes_first_step_and_steering_jumps() {
    let s = scenario("merge");
    let dir = tmp("keyframes");
    let files = demos(&s, &dir, 30);
    let (ds, _) = nearmiss_study::imitation::read_training_data(&s, &files, false).unwrap();
    assert_eq!(ds.keyframe.len(), ds.len());
    let mut firsts = 0;
    let mut jumps = 0;
    for r in 0..ds.len() {
        let first = r == 0 || ds.group[r] != ds.group[r - 1];
        let jump = !first && (ds.y[2 * r] - ds.y[2 * (r - 1)]).abs() > 0.1;
        assert_eq!(ds.keyframe[r], first || jump, "row {r}");
        firsts += usize::from(first);
        jumps += usize::from(jump);
    }
    // 30 episodes per mode, and the aggressive lane changes start with a jump of 0.38 rad.
    assert_eq!(firsts, 60);
    assert!(jumps > 0);
    // A network trained with them weighted keeps the weight on its card.
    let config = TrainConfig {
        keyframe_weight: Some(10),
        ..quick()
    };
    let out = dir.join("coil");
    let summary = train_low_level(&s, &files, &out, false, &config, false, |_| {}).unwrap();
    assert_eq!(summary.card.training.keyframe_weight, Some(10));
    std::fs::remove_dir_all(&dir).ok();
}
