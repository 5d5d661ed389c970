//! `nearmiss replay`: one car under a control sequence, printed as CSV.
//!
//! The contract (kept exactly; the dynamics are cross-checked through it):
//! input header `steer,accel`, one row per tick; output header `t,x,y,heading,speed`, a row for
//! the initial state at t = 0, then one row per tick with the state after that tick, floats in
//! shortest round-trip form. `t` is `k · dt` for row k.

use crate::bounds::{MAX_REPLAY_ACCEL, MAX_REPLAY_STEER, MAX_REPLAY_TICKS};
use crate::user_bail;
use anyhow::{Context, Result};
use nearmiss_sim::{Control, DynamicsModel, Entity, Point, World};
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Flags of `nearmiss replay`.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  printf 'steer,accel\\n0.1,1\\n0.1,1\\n' > c.csv\n  nearmiss replay --init 0,0,1.5708,5 --controls c.csv"
)]
pub struct Args {
    /// Initial state: x (m), y (m), heading (rad, counter-clockwise from +x), speed (m/s).
    #[arg(long, value_name = "X,Y,HEADING,SPEED", allow_hyphen_values = true)]
    init: String,
    /// CSV file with the header `steer,accel` and one row per tick (`-` reads stdin).
    #[arg(long, value_name = "FILE.csv")]
    controls: PathBuf,
    /// Time step, seconds (at most 10).
    #[arg(long, default_value_t = 0.1, value_parser = crate::bounds::replay_dt)]
    dt: f64,
    /// Lower speed clip, m/s (|v| at most 10,000).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true,
          value_parser = crate::bounds::replay_min_speed)]
    min_speed: f64,
    /// Upper speed clip, m/s (at most 10,000, or `inf` for none).
    #[arg(long, default_value = "inf", value_parser = crate::bounds::replay_max_speed)]
    max_speed: f64,
    /// Equations of motion.
    #[arg(long, value_enum, default_value = "bicycle")]
    model: Model,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Model {
    /// CARLO's kinematic bicycle model.
    Bicycle,
    /// The point-mass model of Sadigh et al. (2017).
    PointMass,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let [x, y, heading, speed] = parse_init(&args.init)?;
    // --dt and the clips are finite and bounded by their parsers, the controls by
    // parse_controls: with them every state stays finite (no NaN or inf rows).
    if args.min_speed > args.max_speed {
        user_bail!(
            "--min-speed ({}) must not exceed --max-speed ({})",
            args.min_speed,
            args.max_speed
        );
    }
    let controls = read_controls(&args.controls)?;
    let model = match args.model {
        Model::Bicycle => DynamicsModel::Bicycle,
        Model::PointMass => DynamicsModel::PointMass,
    };
    let mut world = World::new(args.dt, f64::INFINITY, f64::INFINITY);
    let car = world.add(
        Entity::car(Point::new(x, y), heading)
            .with_model(model)
            .with_speed_limits(args.min_speed, args.max_speed)
            .with_speed(speed),
    );
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    writeln!(out, "t,x,y,heading,speed")?;
    let row = |out: &mut BufWriter<_>, k: usize, w: &World| -> std::io::Result<()> {
        let e = w.get(car);
        let c = e.center();
        writeln!(
            out,
            "{},{},{},{},{}",
            k as f64 * args.dt,
            c.x,
            c.y,
            e.heading(),
            e.speed()
        )
    };
    row(&mut out, 0, &world)?;
    for (k, control) in controls.into_iter().enumerate() {
        world.set_control(car, control)?;
        world.tick();
        row(&mut out, k + 1, &world)?;
    }
    out.flush()?;
    Ok(())
}

fn parse_init(s: &str) -> Result<[f64; 4]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        user_bail!("--init expects X,Y,HEADING,SPEED (four numbers), got {s:?}");
    }
    let mut v = [0.0; 4];
    use crate::bounds::{MAX_REPLAY_POSITION, MAX_REPLAY_SPEED};
    let limits = [
        MAX_REPLAY_POSITION,
        MAX_REPLAY_POSITION,
        f64::MAX,
        MAX_REPLAY_SPEED,
    ];
    for (i, (p, name)) in parts.iter().zip(["X", "Y", "HEADING", "SPEED"]).enumerate() {
        match p.parse::<f64>() {
            Ok(f) if f.is_finite() && f.abs() <= limits[i] => v[i] = f,
            Ok(f) if f.is_finite() => user_bail!(
                "--init: {name} must be at most {:e} in magnitude, got {f}",
                limits[i]
            ),
            _ => user_bail!("--init: {name} must be a finite number, got {p:?}"),
        }
    }
    if v[3] < 0.0 {
        user_bail!(
            "--init: SPEED must be ≥ 0 (CARLO's speed is the norm of the velocity), got {}",
            v[3]
        );
    }
    Ok(v)
}

/// Reads the control CSV; every error names the file and the line.
fn read_controls(path: &Path) -> Result<Vec<Control>> {
    let name = if path == Path::new("-") {
        "<stdin>".to_string()
    } else {
        path.display().to_string()
    };
    let reader: Box<dyn BufRead> = if path == Path::new("-") {
        Box::new(std::io::stdin().lock())
    } else {
        // The I/O error's kind says whose it is (a missing file: the user's).
        let f = std::fs::File::open(path).with_context(|| format!("cannot open {name}"))?;
        Box::new(std::io::BufReader::new(f))
    };
    parse_controls(reader, &name)
}

/// A line of the control file; a line that is not UTF-8 (a binary file) is the user's.
fn text_line(line: std::io::Result<String>, name: &str, line_no: usize) -> Result<String> {
    match line {
        Ok(l) => Ok(l),
        Err(e) if e.kind() == std::io::ErrorKind::InvalidData => user_bail!(
            "{name}:{line_no}: not UTF-8 text; expected a CSV file with the header `steer,accel`"
        ),
        Err(e) => Err(e).with_context(|| format!("cannot read {name} at line {line_no}")),
    }
}

fn parse_controls(reader: impl BufRead, name: &str) -> Result<Vec<Control>> {
    let mut lines = reader.lines().enumerate();
    let header = loop {
        match lines.next() {
            Some((i, line)) => {
                let line = text_line(line, name, i + 1)?;
                if !line.trim().is_empty() {
                    break line;
                }
            }
            None => user_bail!("{name}: empty file; expected the header `steer,accel`"),
        }
    };
    let columns: Vec<String> = header
        .trim_start_matches('\u{feff}')
        .split(',')
        .map(|c| c.trim().to_ascii_lowercase())
        .collect();
    let find = |want: &str| columns.iter().position(|c| c == want);
    let (Some(i_steer), Some(i_accel)) = (find("steer"), find("accel")) else {
        let missing: Vec<&str> = ["steer", "accel"]
            .into_iter()
            .filter(|c| find(c).is_none())
            .collect();
        user_bail!(
            "{name}:1: missing column {}; expected the header `steer,accel`, found `{}`",
            missing.join(" and "),
            header.trim()
        );
    };
    let mut controls = Vec::new();
    for (i, line) in lines {
        let line_no = i + 1;
        let line = text_line(line, name, line_no)?;
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != columns.len() {
            user_bail!(
                "{name}:{line_no}: expected {} cells like the header, found {}",
                columns.len(),
                cells.len()
            );
        }
        if controls.len() == MAX_REPLAY_TICKS {
            user_bail!(
                "{name}:{line_no}: more than {MAX_REPLAY_TICKS} control rows; split the file"
            );
        }
        let cell = |idx: usize, col: &str, max: f64| -> Result<f64> {
            match cells[idx].parse::<f64>() {
                Ok(v) if v.is_finite() && v.abs() <= max => Ok(v),
                Ok(v) if v.is_finite() => user_bail!(
                    "{name}:{line_no}: column {col}: expected a number in [-{max}, {max}], found {v}"
                ),
                Ok(v) => user_bail!(
                    "{name}:{line_no}: column {col}: expected a finite number, found {v}"
                ),
                Err(_) => user_bail!(
                    "{name}:{line_no}: column {col}: expected a number, found {:?}",
                    cells[idx]
                ),
            }
        };
        controls.push(Control::new(
            cell(i_steer, "steer", MAX_REPLAY_STEER)?,
            cell(i_accel, "accel", MAX_REPLAY_ACCEL)?,
        ));
    }
    Ok(controls)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Vec<Control>> {
        parse_controls(std::io::Cursor::new(s.to_string()), "c.csv")
    }

    #[test]
    fn parses_and_locates_errors() {
        let ok = parse("steer,accel\n0.1,2\n\n-0.2,-3.5\n").unwrap();
        assert_eq!(ok, vec![Control::new(0.1, 2.0), Control::new(-0.2, -3.5)]);
        let swapped = parse("accel,steer\n2,0.1\n").unwrap();
        assert_eq!(swapped, vec![Control::new(0.1, 2.0)]);
        let msg = |s: &str| parse(s).unwrap_err().to_string();
        assert!(msg("steer\n0.1\n").contains("c.csv:1: missing column accel"));
        assert!(msg("steer,accel\n0.1,2\n0.1,abc\n")
            .contains("c.csv:3: column accel: expected a number"));
        assert!(
            msg("steer,accel\nNaN,2\n").contains("c.csv:2: column steer: expected a finite number")
        );
        assert!(msg("steer,accel\n1,2,3\n").contains("c.csv:2: expected 2 cells"));
        assert!(msg("steer,accel\n0.1,1e308\n")
            .contains("c.csv:2: column accel: expected a number in [-1000, 1000]"));
        assert!(msg("steer,accel\ninf,1\n").contains("c.csv:2: column steer"));
        assert!(msg("").contains("empty file"));
    }

    #[test]
    fn init_is_validated() {
        assert_eq!(parse_init("1, 2,3,4").unwrap(), [1.0, 2.0, 3.0, 4.0]);
        assert!(parse_init("1,2,3").is_err());
        assert!(parse_init("1,2,x,4").is_err());
        assert!(parse_init("1,2,3,-1").is_err());
        assert!(parse_init("1e300,2,3,4").is_err());
        assert!(parse_init("1,2,3,1e308").is_err());
    }
}
