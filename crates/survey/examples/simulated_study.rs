//! A simulated study in the paper's shape (18 trajectories of each of four methods, 49
//! participants, two attention checks), stored, analysed and drawn: a smoke test of the whole
//! path and a look at the figure. Writes into the directory given (default `survey-demo`).
//!
//! `cargo run -p nearmiss-survey --release --example simulated_study -- /tmp/survey-demo`

use nearmiss_survey::{
    analyze, generate_secret, write_csv, write_figure, write_json, AttentionCheck, Item,
    ParticipantId, Scale, Store, Survey, Trajectory,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or("survey-demo".into()));
    std::fs::create_dir_all(&dir)?;
    // Mean "true" rating of each method, for the simulated participants.
    let methods = [
        ("aggressive", 3.2),
        ("timid", 3.9),
        ("il", 4.4),
        ("hreil", 5.3),
    ];
    let mut trajectories = Vec::new();
    for (m, _) in methods {
        for k in 0..18u64 {
            trajectories.push(Trajectory {
                id: format!("t{:02}", trajectories.len() + 1),
                method: m.into(),
                episode: k,
                recording: format!("recordings/{m}-{k}.json"),
            });
        }
    }
    let survey = Survey {
        format: "nearmiss-survey".into(),
        format_version: 1,
        id: "merge-demo".into(),
        scenario: "merge".into(),
        seed: 5003,
        title: "How good is this driving?".into(),
        consent: "You agree to take part.".into(),
        instructions: "Watch each clip, then rate it.".into(),
        question: "How good is this driving?".into(),
        scale: Scale::likert7(),
        trajectories,
        attention_checks: vec![AttentionCheck {
            id: "a1".into(),
            prompt: "To show you are paying attention, choose 2.".into(),
            expected: 2,
        }],
        secret: generate_secret(),
    };
    survey.save(&dir.join("survey.json"))?;
    let db = dir.join("answers.db");
    let _ = std::fs::remove_file(&db);
    let store = Store::open(&db, &survey)?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for k in 0..52 {
        let p = ParticipantId::parse(&format!("worker-{k:02}"))?;
        store.start(&survey, &p)?;
        let careless = k % 25 == 7;
        let quits = k % 17 == 16;
        for (i, item) in survey.order(&p).iter().enumerate() {
            if quits && i > 30 {
                break;
            }
            let rating = match survey.item(item.as_str()) {
                Some(Item::Attention(a)) if !careless => i64::from(a.expected),
                Some(Item::Trajectory(t)) => {
                    let mu = methods
                        .iter()
                        .find(|(m, _)| *m == t.method)
                        .map_or(4.0, |x| x.1);
                    let noise: f64 =
                        rng.random::<f64>() + rng.random::<f64>() + rng.random::<f64>() - 1.5;
                    (mu + 1.6 * noise).round().clamp(1.0, 7.0) as i64
                }
                // A careless participant rates checks like a clip.
                _ => 5,
            };
            store.answer(&survey, &p, item.as_str(), rating)?;
        }
    }
    let answers = store.answers()?;
    let analysis = analyze(&survey, &answers, &store.participants()?);
    print!("{}", analysis.to_text());
    write_csv(&dir.join("answers.csv"), &survey, &answers)?;
    write_json(&dir.join("analysis.json"), &analysis)?;
    write_figure(&dir.join("figures"), &analysis)?;
    Ok(())
}
