//! `nearmiss stress` end to end: its JSON keys, agreement with Monte Carlo on a frequent event,
//! case files that replay the failure they record, and its user errors.

mod common;
use common::{assert_exit, nearmiss, scratch, stderr, stdout};

fn json(args: &[&str]) -> serde_json::Value {
    let o = nearmiss(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn stress_json_has_its_keys_and_agrees_with_monte_carlo() {
    // Halting Car's aggressive expert fails often (about 14 %), so both estimates are tight.
    let ce = json(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "aggressive",
        "--budget",
        "20000",
        "--seed",
        "5",
        "--json",
    ]);
    for key in [
        "failure_probability",
        "ci95",
        "episodes",
        "variance_reduction",
        "parameters",
        "clusters",
    ] {
        assert!(ce.get(key).is_some(), "missing {key}: {ce}");
    }
    assert_eq!(ce["episodes"], 20000);
    let mc = json(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "aggressive",
        "--budget",
        "20000",
        "--seed",
        "6",
        "--method",
        "mc",
        "--json",
    ]);
    let (p, q) = (
        ce["failure_probability"].as_f64().unwrap(),
        mc["failure_probability"].as_f64().unwrap(),
    );
    let (se_p, se_q) = (
        ce["std_error"].as_f64().unwrap(),
        mc["std_error"].as_f64().unwrap(),
    );
    assert!(
        (p - q).abs() < 4.0 * (se_p.powi(2) + se_q.powi(2)).sqrt(),
        "ce {p} vs mc {q}"
    );
    // Same seed, same numbers.
    let again = json(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "aggressive",
        "--budget",
        "20000",
        "--seed",
        "5",
        "--json",
    ]);
    assert_eq!(ce["failure_probability"], again["failure_probability"]);
}

#[test]
fn a_case_file_replays_its_failure() {
    let dir = scratch("stress-cases");
    let cases = dir.join("cases");
    let o = nearmiss(&[
        "stress",
        "--scenario",
        "wrong-direction",
        "--policy",
        "timid",
        "--budget",
        "20000",
        "--cases",
        cases.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let case = cases.join("case-1.toml");
    let text = std::fs::read_to_string(&case).unwrap();
    assert!(
        text.contains("base = \"wrong-direction\"") && text.contains("ado.turn_y"),
        "{text}"
    );
    assert!(cases.join("case-1.gif").exists() && cases.join("failures.json").exists());
    let gif = dir.join("replay.gif");
    let o = nearmiss(&[
        "stress",
        "--replay",
        case.to_str().unwrap(),
        "--render",
        gif.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("collision"), "{}", stdout(&o));
    assert!(std::fs::read(&gif).unwrap().starts_with(b"GIF89a"));
    // `run` takes the case as a scenario: every episode starts from its situation.
    let o = nearmiss(&[
        "run",
        "--scenario",
        case.to_str().unwrap(),
        "--policy",
        "timid",
        "--episodes",
        "50",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["collision_rate"].as_f64().unwrap() > 0.5, "{v}");
}

#[test]
fn stress_refuses_what_it_cannot_do() {
    let o = nearmiss(&["stress", "--scenario", "halting-car", "--policy", "bold"]);
    assert_exit(&o, 2);
    let o = nearmiss(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--budget",
        "10",
    ]);
    assert_exit(&o, 2);
    let o = nearmiss(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--event",
        "crash",
    ]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("min-distance"), "{}", stderr(&o));
    let o = nearmiss(&["stress", "--replay", "/nonexistent/case.toml"]);
    assert_exit(&o, 2);
    let o = nearmiss(&["stress", "--replay", "halting-car"]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("not a case file"), "{}", stderr(&o));
}

#[test]
fn train_hl_trains_on_hard_cases_and_refuses_a_resume_with_others() {
    let dir = scratch("stress-train");
    let cases = dir.join("cases");
    let o = nearmiss(&[
        "stress",
        "--scenario",
        "halting-car",
        "--policy",
        "aggressive",
        "--budget",
        "5000",
        "--cases",
        cases.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let proposal = cases.join("proposal.json");
    let out = dir.join("hl");
    let train = |share: &str, extra: &[&str]| {
        let mut args = vec![
            "train-high-level",
            "--scenario",
            "halting-car",
            "--experts",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--stress",
            proposal.to_str().unwrap(),
            "--stress-share",
            share,
        ];
        args.extend_from_slice(extra);
        nearmiss(&args)
    };
    let o = train("0.5", &["--timesteps", "4096"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("model.json").exists());
    let o = train("0.8", &["--resume", "--timesteps", "8192"]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("situations"), "{}", stderr(&o));
    // A proposal of another scenario is refused.
    let o = nearmiss(&[
        "train-high-level",
        "--scenario",
        "merge",
        "--experts",
        "--out",
        dir.join("m").to_str().unwrap(),
        "--timesteps",
        "4096",
        "--quiet",
        "--stress",
        proposal.to_str().unwrap(),
    ]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("halting-car"), "{}", stderr(&o));
}

#[test]
fn the_documented_case_still_fails() {
    let case = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/stress/wrong-direction-timid/case-1.toml"
    );
    let o = nearmiss(&["stress", "--replay", case]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("collision"), "{}", stdout(&o));
}
