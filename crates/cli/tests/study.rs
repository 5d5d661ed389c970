//! `nearmiss reproduce`, `train-high-level` and `eval` end to end on a tiny study.

use std::path::Path;
use std::process::Output;

mod common;
use common::{nearmiss, stderr};

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// The data files a model in `out/SCENARIO/models/MODEL` was trained on.
fn trained_on(out: &Path, scenario: &str, model: &str) -> Vec<String> {
    json(&out.join(format!("{scenario}/models/{model}/model.json")))["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["path"].as_str().unwrap().to_string())
        .collect()
}

/// `nearmiss eval --scenario halting-car --run RUN EXTRA…`.
fn eval_run(run: &Path, extra: &[&str]) -> Output {
    let run = run.to_str().unwrap();
    let mut args = vec!["eval", "--scenario", "halting-car", "--run", run];
    args.extend_from_slice(extra);
    nearmiss(&args)
}

fn tiny(out: &Path, seed: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "reproduce",
        "--quick",
        "--scenarios",
        "halting-car",
        "--demonstrations",
        "64",
        "--timesteps",
        "4096",
        "--eval-episodes",
        "20",
        "--selection-episodes",
        "40",
        "--seed",
        seed,
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    nearmiss(&args)
}

#[test]
fn reproduce_writes_the_report_results_and_figures_and_resumes() {
    let out = std::env::temp_dir().join(format!("nearmiss-study-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = tiny(&out, "4", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    for method in ["hreil", "il", "aggressive", "timid", "random"] {
        let m = &v["scenarios"]["halting-car"][method];
        for key in [
            "reward_mean",
            "reward_ci95",
            "collision_rate",
            "completion_time_mean",
            "success_rate",
            "episodes",
        ] {
            assert!(m.get(key).is_some(), "{method}.{key} missing: {m}");
        }
        assert_eq!(m["episodes"], 20);
    }
    assert_eq!(v["seed"], 4);
    assert!(v["config"]["high_level"]["ppo"]["total_timesteps"] == 4096);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## halting-car") && report.contains("| hreil |"));
    for fig in ["metrics", "speed", "trajectory", "learning"] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("halting-car/figures/{fig}.{ext}"));
            assert!(p.exists(), "{} missing", p.display());
            assert!(report.contains(&format!("halting-car/figures/{fig}.png")));
        }
    }
    // Not over an existing study without --resume.
    let again = tiny(&out, "4", &[]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("--resume"));
    // --resume keeps every training stage.
    let resumed = tiny(&out, "4", &["--resume"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    let v2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let kept: Vec<bool> = v2["timings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["reused"].as_bool().unwrap())
        .collect();
    assert_eq!(kept, [true, true, true, true, true, false, false]);
    assert_eq!(
        v["scenarios"], v2["scenarios"],
        "same models, same evaluation seed, same numbers"
    );
    // --resume with other flags is refused.
    let other = tiny(&out, "5", &["--resume"]);
    assert_eq!(other.status.code(), Some(2));
    assert!(
        stderr(&other).contains("another configuration"),
        "{}",
        stderr(&other)
    );
    // eval refuses the run's models for another scenario.
    let run = out.join("halting-car");
    let e = nearmiss(&[
        "eval",
        "--scenario",
        "merge",
        "--run",
        run.to_str().unwrap(),
    ]);
    assert_eq!(e.status.code(), Some(2));
    assert!(stderr(&e).contains("halting-car"), "{}", stderr(&e));
    // eval of the run itself, as JSON.
    let e = eval_run(
        &run,
        &[
            "--episodes",
            "10",
            "--json",
            "--out",
            out.join("e.json").to_str().unwrap(),
        ],
    );
    assert!(e.status.success(), "{}", stderr(&e));
    let j: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(j["methods"]["timid"]["episodes"], 10);
    // By default eval plays the study's own held-out episodes (the same numbers) and keeps
    // the study's eval/results.json.
    let own = std::fs::read(run.join("eval/results.json")).unwrap();
    let e = eval_run(&run, &["--episodes", "20", "--json"]);
    assert!(e.status.success(), "{}", stderr(&e));
    let j: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    let eval_seed = &v["config"]["seeds"]["halting-car"]["evaluation[0]"];
    assert_eq!(&j["seed"], eval_seed);
    for method in ["hreil", "il", "aggressive", "timid", "random"] {
        assert_eq!(
            j["methods"][method]["reward_mean"],
            v["scenarios"]["halting-car"][method]["reward_mean"],
            "{method}"
        );
    }
    assert_eq!(std::fs::read(run.join("eval/results.json")).unwrap(), own);
    assert!(run
        .join(format!("eval/results-seed-{eval_seed}.json"))
        .exists());
    // Episodes the study trained on are refused unless asked for.
    let demo_seed = v["config"]["seeds"]["halting-car"]["demonstrations[1]"].to_string();
    let t_json = out.join("t.json");
    let args = [
        "eval",
        "--scenario",
        "halting-car",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "5",
        "--seed",
        &demo_seed,
        "--out",
        t_json.to_str().unwrap(),
    ];
    let e = nearmiss(&args);
    assert_eq!(e.status.code(), Some(2), "{}", stderr(&e));
    assert!(stderr(&e).contains("demonstrations[1]"), "{}", stderr(&e));
    let mut allowed = args.to_vec();
    allowed.push("--allow-training-episodes");
    let e = nearmiss(&allowed);
    assert!(e.status.success(), "{}", stderr(&e));
    // The claims are judged with their statistics and every learned mode is compared.
    let claims = v["claims"]["halting-car"].as_array().unwrap();
    assert_eq!(claims.len(), 5);
    for c in claims {
        assert!(c["verdict"].is_string() && c["test"].is_string(), "{c}");
    }
    assert_eq!(v["modes"]["halting-car"].as_array().unwrap().len(), 2);
    assert!(report.contains("Learned modes against their experts"));
    // The preset selects H-ReIL's decision rule on the selection episodes, and the card,
    // results.json, the report and eval agree on it.
    let d = &v["decisions"]["halting-car"];
    assert_eq!(d["rule"], "select", "{d}");
    assert_eq!(d["episodes"], 40);
    assert_eq!(
        d["selection_seed"],
        v["config"]["seeds"]["halting-car"]["selection[0]"]
    );
    let (g, s) = (
        d["greedy"]["reward_mean"].as_f64().unwrap(),
        d["sampled"]["reward_mean"].as_f64().unwrap(),
    );
    assert_eq!(d["kept"], if g > s { "greedy" } else { "sampled" }, "{d}");
    let card = json(&run.join("models/hreil/model.json"));
    assert_eq!(card["decision"], d["kept"]);
    assert!(report.contains("H-ReIL ") && report.contains("on 40 selection episodes"));
    let e = eval_run(
        &run,
        &[
            "--methods",
            "hreil",
            "--episodes",
            "5",
            "--json",
            "--out",
            out.join("d.json").to_str().unwrap(),
        ],
    );
    assert!(e.status.success(), "{}", stderr(&e));
    let j: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(j["decision"], d["kept"]);
    let e = eval_run(&run, &["--greedy", "--sampled"]);
    assert_eq!(e.status.code(), Some(2), "{}", stderr(&e));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn reproduce_at_many_seeds_summarises_them() {
    let out = std::env::temp_dir().join(format!("nearmiss-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let args = [
        "reproduce",
        "--quick",
        "--scenarios",
        "halting-car",
        "--demonstrations",
        "64",
        "--timesteps",
        "2048",
        "--eval-episodes",
        "20",
        "--seeds",
        "3,9",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = nearmiss(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    for seed in [3, 9] {
        let r: serde_json::Value = serde_json::from_slice(
            &std::fs::read(out.join(format!("seed-{seed}/results.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(r["seed"], seed);
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["seeds"], serde_json::json!([3, 9]));
    let claims = s["scenarios"][0]["claims"].as_array().unwrap();
    assert_eq!(claims.len(), 5);
    for c in claims {
        assert_eq!(c["verdicts"].as_array().unwrap().len(), 2);
    }
    // The quick preset selects H-ReIL's decision rule: each seed's choice is tallied.
    let decisions = s["scenarios"][0]["decisions"].as_array().unwrap();
    assert_eq!(decisions.len(), 2);
    for (d, seed) in decisions.iter().zip([3, 9]) {
        let r = json(&out.join(format!("seed-{seed}/results.json")));
        assert_eq!(*d, r["decisions"]["halting-car"]["kept"], "seed {seed}");
        assert!(d == "sampled" || d == "greedy", "{d}");
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("at 2 seeds")
            && md.contains("## halting-car")
            && md.contains("H-ReIL's decision rule (chosen on the selection episodes): greedy at"),
        "{md}"
    );
    // A resume with other seeds is refused.
    let mut other = args.to_vec();
    other[11] = "3,10";
    other.push("--resume");
    let o = nearmiss(&other);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // `summarize` of the two seeds' studies (given in the other order) makes the same summary
    // from their results.json files, wall times aside.
    let again = out.join("again");
    let o = nearmiss(&[
        "summarize",
        "--out",
        again.to_str().unwrap(),
        out.join("seed-9").to_str().unwrap(),
        out.join("seed-3/results.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(again.join("summary.json")).unwrap()).unwrap();
    let mut s = s;
    s["seconds"] = serde_json::Value::Null;
    t["seconds"] = serde_json::Value::Null;
    assert_eq!(s, t);
    // A scenario given twice at one seed is refused, and so is a directory without results.
    let o = nearmiss(&[
        "summarize",
        "--out",
        again.to_str().unwrap(),
        out.join("seed-3").to_str().unwrap(),
        out.join("seed-3").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("in both"), "{}", stderr(&o));
    let o = nearmiss(&[
        "summarize",
        "--out",
        again.to_str().unwrap(),
        "/nonexistent",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn train_hl_user_errors() {
    let o = nearmiss(&[
        "train-high-level",
        "--scenario",
        "halting-car",
        "--low-level",
        "/nonexistent/model",
        "--out",
        "/tmp/x",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("train-il"), "{}", stderr(&o));
    let o = nearmiss(&[
        "train-high-level",
        "--scenario",
        "halting-car",
        "--out",
        "/tmp/x",
    ]);
    assert_eq!(o.status.code(), Some(2), "needs --low-level or --experts");
    let o = nearmiss(&[
        "train-high-level",
        "--scenario",
        "halting-car",
        "--experts",
        "--out",
        "/tmp/x",
        "--learning-rate",
        "-1",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// Merge's study adds noise-injected demonstrations (the expert drives with steering errors,
/// the clean expert labels) to the CoIL network's data, not to the plain IL baseline's.
#[test]
fn merge_trains_its_coil_network_on_noise_injected_demonstrations_too() {
    let out = std::env::temp_dir().join(format!("nearmiss-study-merge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = nearmiss(&[
        "reproduce",
        "--quick",
        "--scenarios",
        "merge",
        "--demonstrations",
        "64",
        "--timesteps",
        "2048",
        "--eval-episodes",
        "5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let data = out.join("merge/data");
    for mode in ["aggressive", "timid"] {
        let side = json(&data.join(format!("noisy-{mode}.parquet.json")));
        assert_eq!(side["driver"], format!("noisy:0.02:{mode}"), "{side}");
        assert_eq!(side["episodes"], 64, "{side}");
    }
    let (coil, il) = (
        trained_on(&out, "merge", "coil"),
        trained_on(&out, "merge", "il"),
    );
    assert_eq!(coil.len(), 4, "{coil:?}");
    assert!(
        coil.iter().filter(|p| p.contains("noisy-")).count() == 2,
        "{coil:?}"
    );
    assert!(
        il.len() == 2 && il.iter().all(|p| !p.contains("noisy-")),
        "{il:?}"
    );
    // The quick preset's five CoIL restarts, judged on the selection episodes; the kept one
    // is `coil`.
    let selection = json(&out.join("merge/models/coil-selection.json"));
    let runs = selection["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 5, "{selection}");
    let config = json(&out.join("config.json"));
    assert_eq!(
        selection["selection_seed"], config["seeds"]["merge"]["selection[0]"],
        "{selection}"
    );
    let kept = selection["kept"].as_str().unwrap();
    let weights = |dir: &str| {
        std::fs::read(out.join(format!("merge/models/{dir}/model.safetensors"))).unwrap()
    };
    assert_eq!(weights("coil"), weights(kept));
    assert_ne!(weights("coil-run0"), weights("coil-run1"));
    let distances: Vec<f64> = runs
        .iter()
        .map(|r| r["distance"].as_f64().unwrap_or(f64::INFINITY))
        .collect();
    let best = distances.iter().copied().fold(f64::INFINITY, f64::min);
    let k: usize = kept.trim_start_matches("coil-run").parse().unwrap();
    assert_eq!(distances[k], best, "{selection}");
    let _ = std::fs::remove_dir_all(&out);
}

/// The camera preset end to end on one camera scenario, tiny: camera networks, the high level
/// on their features, the five methods evaluated, the results in the state study's shape.
#[test]
fn reproduce_camera_trains_and_evaluates_from_images() {
    let out = std::env::temp_dir().join(format!("nearmiss-camera-study-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = nearmiss(&[
        "reproduce",
        "--camera",
        "--scenarios",
        "cross-traffic-camera",
        "--demonstrations",
        "64",
        "--epochs",
        "1",
        "--samples-per-epoch",
        "512",
        "--timesteps",
        "256",
        "--eval-episodes",
        "6",
        "--seed",
        "5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(v["config"]["preset"], "camera");
    for method in ["hreil", "il", "aggressive", "timid", "random"] {
        let m = &v["scenarios"]["cross-traffic-camera"][method];
        assert_eq!(m["episodes"], 6, "{method}: {m}");
        assert!(m.get("reward_mean").is_some());
    }
    let dir = out.join("cross-traffic-camera/models");
    let card = |d: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join(d).join("model.json")).unwrap()).unwrap()
    };
    assert_eq!(card("coil")["format"], "nearmiss-camera-low-level-1");
    // The preset's two DAgger rounds for Cross Traffic: the learned modes drove, the experts
    // labelled, and the last network trained on all of it.
    for r in [1, 2] {
        for mode in ["aggressive", "timid"] {
            let f = out.join(format!(
                "cross-traffic-camera/data/dagger{r}-{mode}.parquet"
            ));
            assert!(f.exists(), "{}", f.display());
        }
    }
    assert_eq!(card("coil-round0")["format"], "nearmiss-camera-low-level-1");
    assert_eq!(card("coil-round1")["format"], "nearmiss-camera-low-level-1");
    let trained_on = card("coil")["data"].as_array().map_or(0, Vec::len);
    assert_eq!(trained_on, 6, "{}", card("coil"));
    assert_eq!(card("il")["kind"], "plain");
    assert_eq!(card("hreil")["input"], "camera-features");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## cross-traffic-camera"), "{report}");
    // The frame strip: what the camera saw where H-ReIL switched.
    assert!(out.join("cross-traffic-camera/figures/frames.png").exists());
    assert!(
        report.contains("cross-traffic-camera/figures/frames.png"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The per-scenario flags name a scenario the study runs and a value in range; anything else
/// is refused before any work, with the flag and what was expected.
#[test]
fn per_scenario_flags_refuse_what_they_cannot_use() {
    let out = std::env::temp_dir().join(format!("nearmiss-study-flags-{}", std::process::id()));
    for (flag, value, expected) in [
        ("--noise-injection", "merge=0.02", "does not run merge"),
        (
            "--noise-injection",
            "halting-car",
            "expected SCENARIO=VALUE",
        ),
        (
            "--noise-injection",
            "halting-car=lots",
            "radians in [0, 0.5]",
        ),
        (
            "--noise-injection",
            "halting-car=-0.1",
            "radians in [0, 0.5]",
        ),
        (
            "--noise-injection",
            "halting-car=NaN",
            "radians in [0, 0.5]",
        ),
        ("--dagger-rounds", "halting-car=1.5", "integer in 0..=10"),
        ("--dagger-rounds", "halting-car=11", "integer in 0..=10"),
        ("--coil-restarts", "halting-car=0", "integer in 1..=10"),
        ("--coil-restarts", "halting-car=11", "integer in 1..=10"),
        ("--keyframe-weight", "halting-car=0", "integer in 1..=1000"),
        (
            "--keyframe-weight",
            "halting-car=many",
            "integer in 1..=1000",
        ),
        ("--keyframe-weight", "merge=10", "does not run merge"),
        (
            "--switched-demonstrations",
            "halting-car=yes",
            "expected on or off",
        ),
        (
            "--switched-demonstrations",
            "merge=on",
            "does not run merge",
        ),
        (
            "--human-demonstrations",
            "merge=people",
            "does not run merge",
        ),
    ] {
        let o = tiny(&out, "0", &[flag, value]);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains(flag) && e.contains(expected),
            "{flag} {value}: {e}"
        );
        assert!(!out.exists(), "{flag} {value} wrote {out:?}");
    }
}

/// `--switched-demonstrations`: each mode's expert also labels episodes that the experts,
/// switched at random, drove; the CoIL network trains on them, the plain IL baseline does not,
/// and the configuration records them and their seeds. (With `--keyframe-weight` beside them,
/// which one study checks as well as two.)
#[test]
fn switched_demonstrations_join_the_coil_networks_data() {
    let out = std::env::temp_dir().join(format!("nearmiss-study-switched-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = tiny(
        &out,
        "5",
        &[
            "--switched-demonstrations",
            "halting-car=on",
            "--coil-restarts",
            "halting-car=2",
            "--keyframe-weight",
            "halting-car=5",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let selection = json(&out.join("halting-car/models/coil-selection.json"));
    assert_eq!(
        selection["runs"].as_array().unwrap().len(),
        2,
        "{selection}"
    );
    for mode in ["aggressive", "timid"] {
        let side = json(&out.join(format!("halting-car/data/switched-{mode}.parquet.json")));
        assert_eq!(side["driver"], format!("random-mode:{mode}"), "{side}");
        assert_eq!(side["episodes"], 64, "{side}");
    }
    let (coil, il) = (
        trained_on(&out, "halting-car", "coil"),
        trained_on(&out, "halting-car", "il"),
    );
    assert_eq!(coil.len(), 4, "{coil:?}");
    assert_eq!(
        coil.iter()
            .filter(|p| p.contains("/data/switched-"))
            .count(),
        2,
        "{coil:?}"
    );
    assert!(
        il.len() == 2 && il.iter().all(|p| !p.contains("/data/switched-")),
        "{il:?}"
    );
    // `--keyframe-weight`: in the configuration and the CoIL network's card, not the IL one's.
    let card = |model: &str| json(&out.join(format!("halting-car/models/{model}/model.json")));
    assert_eq!(card("coil")["training"]["keyframe_weight"], 5);
    assert!(card("il")["training"].get("keyframe_weight").is_none());
    let config = json(&out.join("config.json"));
    assert_eq!(
        config["scenario_imitation"]["halting-car"]["keyframe_weight"],
        5
    );
    let switched = config["switched_demonstrations"].as_array().unwrap();
    assert!(switched.contains(&"halting-car".into()), "{switched:?}");
    let seeds = &config["seeds"]["halting-car"];
    assert!(seeds["switched-demonstrations[1]"].is_u64(), "{seeds}");
    assert_ne!(
        seeds["switched-demonstrations[0]"],
        seeds["demonstrations[0]"]
    );
    let _ = std::fs::remove_dir_all(&out);
}
