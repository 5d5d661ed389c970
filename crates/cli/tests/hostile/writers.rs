//! Hostile-input tests: writers (issue 16).
