//! The columns of a demonstrations file.
//!
//! One row per low-level step, in episode order then step order:
//!
//! | column | Arrow type | meaning |
//! |---|---|---|
//! | `episode` | UInt64 | episode index (its draws derive from the seed and this index) |
//! | `step` | UInt32 | step index within the episode, from 0 |
//! | `t` | Float64 | simulated time at the observation, seconds |
//! | `setting` | Dictionary(UInt8, Utf8) | `difficult` or `easy` |
//! | one per observation component | Float32 | the observation the action was computed from, named as in the scenario (`ego.y`, `ado.visible`, …) |
//! | `steer` | Float32 | steering applied, radians (clipped to the scenario's bounds) |
//! | `accel` | Float32 | acceleration applied, m/s² (clipped to the scenario's bounds) |
//! | `mode` | Dictionary(UInt8, Utf8) | mode name |
//! | `mode_index` | UInt8 | index of the mode in the scenario's `modes` |
//! | `reward` | Float32 | reward of this step |
//! | `terminated`, `truncated`, `collision`, `destination` | Boolean | what the step led to |
//!
//! A row is (o_t, a_t, r_t, flags after the step); the final observation of an episode, which
//! no action follows, is not stored. An observation component whose name equals a fixed
//! column's (only `t` can) is stored as `obs.NAME`; the sidecar lists every column.

use arrow_schema::{DataType, Field, Schema, SchemaRef};
use std::sync::Arc;

/// Fixed columns before the observation.
pub const LEADING: [&str; 4] = ["episode", "step", "t", "setting"];
/// Fixed columns after the observation.
pub const TRAILING: [&str; 9] = [
    "steer",
    "accel",
    "mode",
    "mode_index",
    "reward",
    "terminated",
    "truncated",
    "collision",
    "destination",
];
/// The action columns, in order.
pub const ACTION: [&str; 2] = ["steer", "accel"];
/// The values of the `setting` dictionary (key 0 is difficult, 1 easy).
pub const SETTINGS: [&str; 2] = ["difficult", "easy"];

/// The column that holds observation component `name`.
pub fn observation_column(name: &str) -> String {
    if LEADING.contains(&name) || TRAILING.contains(&name) {
        format!("obs.{name}")
    } else {
        name.to_string()
    }
}

/// Every column name, in file order, for these observation columns.
pub fn column_names(observation_columns: &[String]) -> Vec<String> {
    LEADING
        .iter()
        .map(|s| s.to_string())
        .chain(observation_columns.iter().cloned())
        .chain(TRAILING.iter().map(|s| s.to_string()))
        .collect()
}

fn dictionary() -> DataType {
    DataType::Dictionary(Box::new(DataType::UInt8), Box::new(DataType::Utf8))
}

/// The Arrow type of every column, in file order.
pub fn column_types(observation_columns: usize) -> Vec<DataType> {
    let mut v = vec![
        DataType::UInt64,
        DataType::UInt32,
        DataType::Float64,
        dictionary(),
    ];
    v.extend(std::iter::repeat_n(DataType::Float32, observation_columns));
    v.extend([
        DataType::Float32,
        DataType::Float32,
        dictionary(),
        DataType::UInt8,
        DataType::Float32,
        DataType::Boolean,
        DataType::Boolean,
        DataType::Boolean,
        DataType::Boolean,
    ]);
    v
}

/// The Arrow schema of a file with these observation columns (no column is nullable).
pub fn arrow_schema(observation_columns: &[String]) -> SchemaRef {
    let fields: Vec<Field> = column_names(observation_columns)
        .into_iter()
        .zip(column_types(observation_columns.len()))
        .map(|(n, t)| Field::new(n, t, false))
        .collect();
    Arc::new(Schema::new(fields))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observation_names_are_kept_unless_they_clash() {
        assert_eq!(observation_column("ego.y"), "ego.y");
        assert_eq!(observation_column("t"), "obs.t");
    }

    #[test]
    fn schema_orders_columns() {
        let s = arrow_schema(&["ego.y".into(), "ado.visible".into()]);
        let names: Vec<&str> = s.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(
            names,
            [
                "episode",
                "step",
                "t",
                "setting",
                "ego.y",
                "ado.visible",
                "steer",
                "accel",
                "mode",
                "mode_index",
                "reward",
                "terminated",
                "truncated",
                "collision",
                "destination"
            ]
        );
        assert_eq!(s.field(4).data_type(), &DataType::Float32);
    }
}
