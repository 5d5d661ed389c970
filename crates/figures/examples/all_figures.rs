//! Writes every figure from synthetic data, to look at them:
//! `cargo run -p nearmiss-figures --release --example all_figures -- DIR`
//! (default DIR: a `nearmiss-figures-demo` folder in the system temp dir).

use std::path::PathBuf;

use nearmiss_figures::{
    completion_curve, learning_curve, method_bars, speed_profile, trajectory, CompletionSeries,
    FigureError, LearningSeries, MethodStats, ProfilePoint, Rect, SpeedRun, TrajectoryScene,
    NO_MODE,
};

/// A tiny deterministic generator (xorshift64*), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() -> Result<(), FigureError> {
    let dir = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("nearmiss-figures-demo"));
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);

    // 1. Bars.
    let stats = |name: &str, r: f64, ci: f64, c: f64, t: f64, s: f64| {
        MethodStats::drawn(name, (r, ci), c, t, s, 100)
    };
    let methods = vec![
        stats("hreil", 21.3, 2.1, 0.04, 13.2, 0.97),
        stats("il", -8.4, 6.3, 0.42, 15.8, 0.62),
        stats("aggressive", 4.2, 7.5, 0.56, 9.6, 0.72),
        stats("timid", 11.7, 1.2, 0.0, 24.9, 1.0),
        stats("random", 6.5, 4.4, 0.28, 12.7, 0.86),
    ];
    method_bars("cross-traffic", &methods, &dir.join("bars"))?;
    let mut partial = methods.clone();
    partial[1].metrics.completion_time_mean = f64::NAN;
    partial[1].metrics.success_rate = f64::NAN;
    partial[3].metrics.reward_ci95 = f64::NAN;
    partial.push(stats("my-variant", f64::NAN, f64::NAN, f64::NAN, 11.0, 0.5));
    method_bars("halting-car", &partial, &dir.join("bars-partial"))?;

    // 2. Speed profiles (Halting Car): aggressive mode 0, timid mode 1; risky zone 35–75 m.
    let mode_names = vec!["aggressive".to_string(), "timid".to_string()];
    let mut runs = Vec::new();
    for method in ["timid", "aggressive", "il", "hreil"] {
        for _ in 0..20 {
            let crash_at = 45.0 + 25.0 * rng.next();
            let crashes = match method {
                "aggressive" => rng.next() < 0.5,
                "il" => rng.next() < 0.3,
                "hreil" => rng.next() < 0.08,
                _ => false,
            };
            let mut points = Vec::new();
            let (mut x, mut v) = (0.0, 2.0 + rng.next());
            while x < 100.0 {
                let risky = (35.0..75.0).contains(&x);
                let mode = match method {
                    "timid" => 1,
                    "aggressive" => 0,
                    "il" => NO_MODE,
                    _ => usize::from(risky),
                };
                let target = match (method, mode) {
                    ("il", _) => 7.0,
                    (_, 1) => 4.5,
                    _ => 10.5,
                } + rng.next()
                    - 0.5;
                v += (target - v) * 0.15;
                points.push(ProfilePoint {
                    position: x,
                    speed: v,
                    mode,
                });
                x += v * 0.1 * 5.0;
                if crashes && x > crash_at {
                    break;
                }
            }
            runs.push(SpeedRun {
                method: method.into(),
                points,
                collision: crashes,
            });
        }
    }
    speed_profile(
        "Halting Car: speed vs position",
        &runs,
        &mode_names,
        &dir.join("speed"),
    )?;
    let hreil_only: Vec<SpeedRun> = runs
        .iter()
        .filter(|r| r.method == "hreil")
        .cloned()
        .collect();
    speed_profile(
        "Wrong Direction: H-ReIL only",
        &hreil_only,
        &mode_names,
        &dir.join("speed-one"),
    )?;

    // 3. Trajectory (Cross Traffic): ego drives north, the ado car east, a building occludes.
    let ego: Vec<(f64, f64, usize)> = (0..60)
        .map(|t| {
            let t = t as f64;
            let y = if t < 20.0 {
                t * 1.5
            } else if t < 35.0 {
                30.0 + (t - 20.0) * 0.5
            } else {
                37.5 + (t - 35.0) * 1.8
            };
            (2.0, y, usize::from((20.0..35.0).contains(&t)))
        })
        .collect();
    let scene = TrajectoryScene {
        obstacles: vec![
            Rect {
                centre: (-25.0, 20.0),
                size: (40.0, 30.0),
                heading: 0.0,
            },
            Rect {
                centre: (30.0, 20.0),
                size: (40.0, 30.0),
                heading: 0.0,
            },
            Rect {
                centre: (-25.0, 75.0),
                size: (40.0, 30.0),
                heading: 0.0,
            },
            Rect {
                centre: (30.0, 75.0),
                size: (40.0, 30.0),
                heading: 0.2,
            },
        ],
        ego,
        ados: vec![(0..60).map(|t| (-60.0 + t as f64 * 2.2, 43.0)).collect()],
        mode_names: mode_names.clone(),
        x_range: (-50.0, 50.0),
        y_range: (0.0, 100.0),
    };
    trajectory(
        "Cross Traffic: H-ReIL, one episode",
        &scene,
        &dir.join("trajectory"),
    )?;

    // 4. Completion rate vs time limit, 500 runs.
    let mut series = Vec::new();
    for (method, mean, spread, fail) in [
        ("hreil", 13.0, 3.0, 0.04),
        ("il", 16.0, 5.0, 0.35),
        ("aggressive", 9.0, 1.5, 0.55),
        ("timid", 24.0, 3.0, 0.0),
        ("random", 12.5, 4.0, 0.25),
    ] {
        let completion_times = (0..500)
            .map(|_| (rng.next() >= fail).then(|| mean + spread * (rng.next() + rng.next() - 1.0)))
            .collect();
        series.push(CompletionSeries {
            method: method.into(),
            completion_times,
        });
    }
    completion_curve(
        "Cross Traffic: completion within a time limit",
        &series,
        &dir.join("completion"),
    )?;

    // 5. Learning curves.
    let curves: Vec<LearningSeries> = [("hreil", 1.0, 0.0), ("seed 2", 0.8, 5.0)]
        .iter()
        .map(|(label, speed, offset)| LearningSeries {
            label: label.to_string(),
            points: (0..400)
                .map(|i| {
                    let step = i as f64 * 500.0;
                    let ret = -20.0
                        + 35.0 * (step * speed / 60_000.0).tanh()
                        + offset
                        + 12.0 * (rng.next() - 0.5);
                    (step, ret)
                })
                .collect(),
        })
        .collect();
    learning_curve(
        "High-level PPO: Cross Traffic",
        &curves,
        &dir.join("learning"),
    )?;

    // Odd inputs, to see how they are shown: no data at all, NaN, single points.
    let odd = dir.join("odd");
    method_bars("empty", &[], &odd.join("bars-empty"))?;
    let nan = stats("hreil", f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    method_bars(
        "all-nan",
        &[nan, stats("timid", -40.0, 90.0, 1.0, 0.0, 0.0)],
        &odd.join("bars-nan"),
    )?;
    speed_profile("no runs", &[], &mode_names, &odd.join("speed-empty"))?;
    let single = SpeedRun {
        method: "hreil".into(),
        points: vec![ProfilePoint {
            position: 3.0,
            speed: 4.0,
            mode: 7,
        }],
        collision: true,
    };
    speed_profile(
        "one point",
        &[single],
        &mode_names,
        &odd.join("speed-single"),
    )?;
    let empty_scene = TrajectoryScene {
        obstacles: vec![],
        ego: vec![(1.0, 2.0, 0)],
        ados: vec![vec![]],
        mode_names: vec![],
        x_range: (f64::NAN, 0.0),
        y_range: (0.0, 0.0),
    };
    trajectory(
        "one ego point, no ranges",
        &empty_scene,
        &odd.join("trajectory-single"),
    )?;
    let never = vec![
        CompletionSeries {
            method: "aggressive".into(),
            completion_times: vec![None; 10],
        },
        CompletionSeries {
            method: "nobody".into(),
            completion_times: vec![],
        },
    ];
    completion_curve("never completed", &never, &odd.join("completion-never"))?;
    let lone = vec![LearningSeries {
        label: "hreil".into(),
        points: vec![(100.0, 2.0), (f64::NAN, 1.0)],
    }];
    learning_curve("a single point", &lone, &odd.join("learning-single"))?;
    learning_curve("nothing", &[], &odd.join("learning-empty"))?;

    println!("figures written to {}", dir.display());
    Ok(())
}
