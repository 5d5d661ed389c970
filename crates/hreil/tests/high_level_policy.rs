//! The H-ReIL high-level policy on a driving scenario: Proposition 2's consequence, determinism, and
//! model files that do not fit.

use nearmiss_hreil::evaluation::{self, EvalConfig, Models};
use nearmiss_hreil::high_level_policy::{train_high_level, HighLevelConfig, HighLevelModel};
use nearmiss_scenarios::{Scenario, SettingChoice};
use std::path::PathBuf;
use std::sync::Arc;

fn scenario(name: &str) -> Arc<Scenario> {
    Arc::new(Scenario::builtin(name).unwrap().unwrap())
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nearmiss-high-level-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(timesteps: u64) -> HighLevelConfig {
    let mut c = HighLevelConfig::default();
    c.ppo.total_timesteps = timesteps;
    c
}

/// Proposition 2: the optimal high-level policy is at least as good as keeping any one mode. The
/// trained one must not be worse than the best constant mode beyond the confidence interval.
#[test]
fn trained_high_level_policy_is_not_worse_than_the_best_single_mode() {
    let s = scenario("halting-car");
    let out = tmp("prop2");
    let model = train_high_level(&s, None, &out, &config(150_000), false, |_| {}).unwrap();
    assert!(out.join("training.csv").exists());
    let models = Models {
        hreil: Some(HighLevelModel::load(&out, &s).unwrap()),
        ..Models::default()
    };
    let names: Vec<String> = ["hreil", "aggressive", "timid"].map(String::from).to_vec();
    let methods = evaluation::methods(&s, &models, &names).unwrap();
    let cfg = EvalConfig {
        decision: None,
        episodes: 600,
        seed: 12345,
        setting: SettingChoice::Mixed,
        decision_steps: None,
        record: 0,
    };
    let r = evaluation::evaluate(&s, &models, &methods, &cfg).unwrap();
    let h = &r[0].metrics;
    let best = r[1..]
        .iter()
        .map(|x| &x.metrics)
        .max_by(|a, b| a.reward_mean.total_cmp(&b.reward_mean))
        .unwrap();
    assert!(
        h.reward_mean + h.reward_ci95 >= best.reward_mean,
        "hreil {:.2} ± {:.2} vs best single mode {:.2} ± {:.2}",
        h.reward_mean,
        h.reward_ci95,
        best.reward_mean,
        best.reward_ci95
    );
    assert_eq!(model.decision_steps, 5);
    let _ = std::fs::remove_dir_all(&out);
}

/// The same seed gives the same policy, with one thread or two.
#[test]
fn training_is_deterministic_for_a_seed_whatever_the_thread_count() {
    let s = scenario("wrong-direction");
    let run = |threads: usize, tag: &str| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = tmp(tag);
        let m = pool
            .install(|| train_high_level(&s, None, &out, &config(8192), false, |_| {}))
            .unwrap();
        let _ = std::fs::remove_dir_all(&out);
        m.policy
    };
    assert_eq!(run(1, "det1"), run(2, "det2"));
}

#[test]
fn a_model_of_another_scenario_or_a_corrupt_file_is_refused() {
    let s = scenario("halting-car");
    let out = tmp("refuse");
    train_high_level(&s, None, &out, &config(2048), false, |_| {}).unwrap();
    let err = HighLevelModel::load(&out, &scenario("merge")).unwrap_err();
    assert!(err.to_string().contains("halting-car"), "{err}");
    let card = out.join("model.json");
    let text = std::fs::read_to_string(&card).unwrap();
    std::fs::write(&card, &text[..text.len() / 2]).unwrap();
    let err = HighLevelModel::load(&out, &s).unwrap_err();
    assert!(err.to_string().contains("model.json"), "{err}");
    std::fs::write(&card, "{\"format\": \"nearmiss-model-1\"}").unwrap();
    let err = HighLevelModel::load(&out, &s).unwrap_err();
    assert!(err.to_string().contains("not a high-level model"), "{err}");
    // Trained over the experts: refuses to drive learned modes it has never seen.
    let m = {
        std::fs::write(&card, text).unwrap();
        HighLevelModel::load(&out, &s).unwrap()
    };
    assert!(m.check_low_level(None).is_ok());
    let _ = std::fs::remove_dir_all(&out);
}

/// The card says how the policy picks its mode; an evaluation follows it unless told
/// otherwise, and a card written before the field existed samples.
#[test]
fn the_cards_decision_rule_drives_the_evaluation() {
    use nearmiss_hreil::high_level_policy::Decision;
    let s = scenario("halting-car");
    let out = tmp("decision");
    let mut model = train_high_level(&s, None, &out, &config(8192), false, |_| {}).unwrap();
    assert_eq!(model.decision, Decision::Sampled);
    let names = vec!["hreil".to_string()];
    let episodes = |decision: Option<Decision>| {
        let models = Models {
            hreil: Some(HighLevelModel::load(&out, &s).unwrap()),
            ..Models::default()
        };
        let methods = evaluation::methods(&s, &models, &names).unwrap();
        let cfg = EvalConfig {
            decision,
            episodes: 60,
            seed: 777,
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 0,
        };
        evaluation::evaluate(&s, &models, &methods, &cfg).unwrap()[0]
            .episodes
            .clone()
    };
    let sampled = episodes(Some(Decision::Sampled));
    let greedy = episodes(Some(Decision::Greedy));
    assert_ne!(
        sampled, greedy,
        "a barely trained policy is not deterministic"
    );
    assert_eq!(episodes(None), sampled);
    model.decision = Decision::Greedy;
    model.save(&out).unwrap();
    assert_eq!(episodes(None), greedy);
    assert_eq!(episodes(Some(Decision::Sampled)), sampled);
    // An older card, without the field.
    let path = out.join("model.json");
    let mut card: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(card["decision"], "greedy");
    card.as_object_mut().unwrap().remove("decision");
    std::fs::write(&path, serde_json::to_vec(&card).unwrap()).unwrap();
    assert_eq!(
        HighLevelModel::load(&out, &s).unwrap().decision,
        Decision::Sampled
    );
    assert_eq!(episodes(None), sampled);
    // An unknown rule is a corrupt card, not a silent default.
    card["decision"] = "argmax".into();
    std::fs::write(&path, serde_json::to_vec(&card).unwrap()).unwrap();
    let err = HighLevelModel::load(&out, &s).unwrap_err().to_string();
    assert!(err.contains("corrupt high-level model"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}
