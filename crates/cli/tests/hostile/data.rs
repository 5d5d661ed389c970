//! Hostile-input tests: data (issue 16).
