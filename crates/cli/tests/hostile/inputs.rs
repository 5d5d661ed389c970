//! Hostile-input tests: inputs (issue 16).
