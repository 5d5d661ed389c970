use super::*;
use crate::design::{AttentionCheck, ItemKind, Trajectory};

/// A survey whose trajectories have the given methods (`t1`, `t2`, … in order) and one
/// attention check `a1` expecting 2.
fn survey(methods: &[&str]) -> Survey {
    let mut s = crate::design::tests::sample(&["x"], 0);
    s.trajectories = methods
        .iter()
        .enumerate()
        .map(|(i, m)| Trajectory {
            id: format!("t{}", i + 1),
            method: (*m).to_string(),
            episode: i as u64,
            recording: format!("r{i}.json"),
        })
        .collect();
    s.attention_checks = vec![AttentionCheck {
        id: "a1".into(),
        prompt: "choose 2".into(),
        expected: 2,
    }];
    s
}

fn participant(id: &str) -> ParticipantRow {
    ParticipantRow {
        id: id.into(),
        started_at: "2026-01-01T00:00:00.000Z".into(),
        consented: true,
        completed_at: None,
        code: None,
    }
}

/// `participant`'s answers: `ratings[i]` to `t{i+1}`, then `check` to `a1`.
fn answers(participant: &str, ratings: &[i64], check: Option<i64>) -> Vec<AnswerRow> {
    let mut out: Vec<AnswerRow> = ratings
        .iter()
        .enumerate()
        .map(|(i, &r)| AnswerRow {
            participant: participant.into(),
            item: format!("t{}", i + 1),
            kind: ItemKind::Trajectory,
            rating: r,
            answered_at: format!("2026-01-01T00:00:{i:02}.000Z"),
        })
        .collect();
    if let Some(r) = check {
        out.push(AnswerRow {
            participant: participant.into(),
            item: "a1".into(),
            kind: ItemKind::Attention,
            rating: r,
            answered_at: "2026-01-01T00:01:00.000Z".into(),
        });
    }
    out
}

fn close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b}");
}

/// il first in the file, then four hreil: the analysis still puts hreil first.
fn paper_like() -> (Survey, Vec<AnswerRow>, Vec<ParticipantRow>) {
    let s = survey(&[
        "il", "il", "il", "il", "il", "hreil", "hreil", "hreil", "hreil",
    ]);
    let mut rows = Vec::new();
    // Included: il [3, 4, 4, 2, 5], hreil [5, 6, 7, 6].
    rows.extend(answers("good", &[3, 4, 4, 2, 5, 5, 6, 7, 6], Some(2)));
    // Failed the check: excluded, their ratings must not count.
    rows.extend(answers("careless", &[7, 7, 7, 7, 7, 1, 1, 1, 1], Some(5)));
    // Did not finish.
    rows.extend(answers("quitter", &[1, 1], None));
    let people = vec![
        participant("good"),
        participant("careless"),
        participant("quitter"),
        ParticipantRow {
            consented: false,
            ..participant("declined")
        },
    ];
    (s, rows, people)
}

#[test]
fn the_pipeline_reproduces_the_hand_computed_tests() {
    let (s, rows, people) = paper_like();
    let a = analyze(&s, &rows, &people);
    assert_eq!(
        a.participants,
        Counts {
            started: 4,
            completed: 2,
            included: 1,
            excluded_incomplete: 2,
            excluded_attention: 1,
        }
    );
    let ids: Vec<(&str, &ExclusionReason)> = a
        .exclusions
        .iter()
        .map(|e| (e.participant.as_str(), &e.reason))
        .collect();
    assert_eq!(
        ids,
        vec![
            (
                "careless",
                &ExclusionReason::FailedAttention {
                    checks: vec![FailedCheck {
                        id: "a1".into(),
                        expected: 2,
                        given: 5
                    }]
                }
            ),
            ("declined", &ExclusionReason::NoConsent),
            (
                "quitter",
                &ExclusionReason::Incomplete {
                    answered: 2,
                    total: 10
                }
            ),
        ]
    );
    let names: Vec<&str> = a.methods.iter().map(|m| m.method.as_str()).collect();
    assert_eq!(names, ["hreil", "il"]);
    let h = &a.methods[0].ratings;
    assert_eq!(h.n, 4);
    close(h.mean.unwrap(), 6.0, 1e-12);
    // 6 ± t(0.975, 3) · √(2/3) / 2; upper end 7.2992282636251105 from SciPy.
    close(h.ci95.unwrap().1, 7.299_228_263_625_11, 1e-9);
    close(a.methods[1].ratings.mean.unwrap(), 3.6, 1e-12);

    assert_eq!(a.comparisons.len(), 1);
    let c = &a.comparisons[0];
    assert_eq!(c.method, "il");
    close(c.mean_difference.unwrap(), 2.4, 1e-12);
    // The numbers of stats::tests::welch_by_hand and mann_whitney_with_ties_by_hand.
    let w = c.welch.tested().unwrap();
    close(w.t, 3.674_234_614_174_767, 1e-9);
    close(w.df, 6.959_082_542_828_825, 1e-9);
    close(w.p, 0.008_001_922_858_589_377, 1e-6);
    let m = c.mann_whitney.tested().unwrap();
    close(m.u, 19.5, 1e-12);
    close(m.p, 0.025_573_669_368_214_636, 1e-6);
    // One included participant: their difference is the mean difference, no interval.
    assert_eq!(c.within_participant.n, 1);
    close(c.within_participant.mean.unwrap(), 2.4, 1e-12);
    assert_eq!(c.within_participant.ci95, None);

    let text = a.to_text();
    for needle in [
        "4 started, 2 completed, 1 included",
        "excluded careless: failed a1 (expected 2, gave 5)",
        "excluded quitter: incomplete (2 of 10 items)",
        "H-ReIL",
        "0.0080",
        "**",
        "0.0256",
        "+2.40",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from\n{text}");
    }
    assert!(!text.to_lowercase().contains("nan"), "{text}");
    let json = serde_json::to_string(&a).unwrap();
    assert_eq!(serde_json::from_str::<Analysis>(&json).unwrap(), a);
}

#[test]
fn one_rating_leaves_the_interval_undefined_not_nan() {
    let s = survey(&["hreil", "hreil", "timid"]);
    let rows = answers("p1", &[6, 7, 3], Some(2));
    let a = analyze(&s, &rows, &[participant("p1")]);
    let timid = &a.methods[1];
    assert_eq!(
        (timid.ratings.n, timid.ratings.sd, timid.ratings.ci95),
        (1, None, None)
    );
    let c = &a.comparisons[0];
    assert!(matches!(c.welch, Testable::NotTestable { .. }));
    assert!(c.mann_whitney.tested().is_some(), "U needs no variance");
    let text = a.to_text();
    assert!(text.contains("undefined (fewer than 2 ratings)"), "{text}");
    assert!(text.contains("Welch not testable: fewer than 2"), "{text}");
    assert!(!text.to_lowercase().contains("nan"), "{text}");
    let json = serde_json::to_string(&a).unwrap();
    assert!(json.contains("\"ci95\":null") && json.contains("\"status\":\"not_testable\""));
    assert!(!json.contains("NaN"));
}

#[test]
fn identical_ratings_are_not_testable() {
    let s = survey(&["hreil", "hreil", "il", "il"]);
    let mut rows = answers("p1", &[4, 4, 4, 4], Some(2));
    rows.extend(answers("p2", &[4, 4, 4, 4], Some(2)));
    let a = analyze(&s, &rows, &[participant("p1"), participant("p2")]);
    assert_eq!(a.methods[0].ratings.sd, Some(0.0));
    let c = &a.comparisons[0];
    assert_eq!(c.mean_difference, Some(0.0));
    assert!(
        matches!(&c.welch, Testable::NotTestable { reason } if reason.contains("zero variance"))
    );
    assert!(matches!(c.mann_whitney, Testable::NotTestable { .. }));
    let text = a.to_text();
    assert!(text.contains("not testable"), "{text}");
    assert!(!text.to_lowercase().contains("nan"), "{text}");
}

#[test]
fn without_hreil_nothing_is_compared() {
    let s = survey(&["il", "timid"]);
    let rows = answers("p1", &[3, 5], Some(2));
    let a = analyze(&s, &rows, &[participant("p1")]);
    assert!(a.comparisons.is_empty());
    assert_eq!(a.methods.len(), 2);
    assert!(a
        .notes
        .iter()
        .any(|n| n.contains("no trajectories of method \"hreil\"")));
    assert!(a.to_text().contains("Note: the survey has no trajectories"));
}

#[test]
fn nobody_included_and_stray_rows() {
    let s = survey(&["hreil", "il"]);
    let mut rows = answers("ghost", &[3, 5], Some(2));
    rows.push(AnswerRow {
        item: "t99".into(),
        ..answers("p1", &[3], None)[0].clone()
    });
    let a = analyze(&s, &rows, &[participant("p1")]);
    assert_eq!(a.participants.included, 0);
    assert_eq!(a.methods[0].ratings.n, 0);
    assert_eq!(a.comparisons[0].mean_difference, None);
    assert!(a.notes.iter().any(|n| n.contains("never started")));
    assert!(a.notes.iter().any(|n| n.contains("not in the survey")));
    let text = a.to_text();
    assert!(!text.to_lowercase().contains("nan"), "{text}");
}

#[test]
fn stars_and_p_values() {
    assert_eq!(stars(0.0004), "***");
    assert_eq!(stars(0.004), "**");
    assert_eq!(stars(0.04), "*");
    assert_eq!(stars(0.5), "n.s.");
    assert_eq!(format_p(0.008_001_9), "0.0080");
    assert_eq!(format_p(0.000_012_34), "1.2e-5");
    assert_eq!(format_p(0.0), "< 1e-16");
}

#[test]
fn csv_json_and_figure_are_written() {
    let (s, rows, people) = paper_like();
    let dir = crate::store::tests::TempDir::new("export");
    let csv = dir.0.join("answers.csv");
    crate::write_csv(&csv, &s, &rows).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "participant,item,kind,method,episode,rating,answered_at"
    );
    assert_eq!(lines.len(), rows.len() + 1);
    assert_eq!(
        lines[1],
        "good,t1,trajectory,il,0,3,2026-01-01T00:00:00.000Z"
    );
    assert!(lines.contains(&"good,a1,attention,,,2,2026-01-01T00:01:00.000Z"));
    assert!(lines.iter().all(|l| l.split(',').count() == 7));

    let a = analyze(&s, &rows, &people);
    crate::write_json(&dir.0.join("analysis.json"), &a).unwrap();
    let back: Analysis =
        serde_json::from_slice(&std::fs::read(dir.0.join("analysis.json")).unwrap()).unwrap();
    assert_eq!(back, a);

    let figures = dir.0.join("figures");
    crate::write_figure(&figures, &a).unwrap();
    for ext in ["png", "svg"] {
        let bytes = std::fs::read(figures.join(format!("ratings.{ext}"))).unwrap();
        assert!(bytes.len() > 1000, "{ext}: {} bytes", bytes.len());
    }
    let svg = std::fs::read_to_string(figures.join("ratings.svg")).unwrap();
    assert!(svg.contains("p = 0.0080"), "the Welch p-value is drawn");
    let listed: Vec<String> = std::fs::read_dir(&figures)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(listed.len(), 2, "no temporary files left: {listed:?}");
}
