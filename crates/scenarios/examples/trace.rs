use nearmiss_scenarios::*;
use std::sync::Arc;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let sc = Arc::new(Scenario::load(&a[1]).unwrap());
    let mut pol = sc.named_policy(&a[2]).unwrap();
    let ep: u64 = a[3].parse().unwrap();
    let every: u32 = a.get(4).map(|s| s.parse().unwrap()).unwrap_or(5);
    let mut env = Env::new(
        sc.clone(),
        if std::env::var("EASY").is_ok() {
            SettingChoice::Easy
        } else {
            SettingChoice::Difficult
        },
    );
    let mut k = 0;
    let s = run_episode(&mut env, &mut pol, 0, ep, |rec| {
        let (env, act, out) = (rec.env, &rec.outcome.info.applied, rec.outcome);
        k += 1;
        if k % every == 0 || out.terminated {
            let w = env.world();
            let ents: Vec<String> = w
                .entities()
                .iter()
                .filter(|e| e.is_movable())
                .map(|e| {
                    format!(
                        "({:.1},{:.1} v{:.1} h{:.2})",
                        e.center().x,
                        e.center().y,
                        e.speed(),
                        e.heading()
                    )
                })
                .collect();
            println!(
                "t={:.1} a=({:.2},{:.2}) vis={} {} {}",
                out.info.t,
                act.steering,
                act.acceleration,
                out.info.ado_visible,
                ents.join(" "),
                if out.info.collision { "COLLISION" } else { "" }
            );
        }
    })
    .unwrap();
    println!("{s:?}");
}
