//! The pages and scripts, embedded in the binary (no front-end build step). Only these names
//! are served: a request for anything else is a 404, so no path reaches the file system.

/// `(name, content type, bytes)` of every asset.
const ASSETS: [(&str, &str, &str); 10] = [
    ("index.html", HTML, include_str!("../assets/index.html")),
    ("drive.html", HTML, include_str!("../assets/drive.html")),
    ("replay.html", HTML, include_str!("../assets/replay.html")),
    ("survey.html", HTML, include_str!("../assets/survey.html")),
    ("results.html", HTML, include_str!("../assets/results.html")),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../assets/style.css"),
    ),
    ("view.js", JS, include_str!("../assets/view.js")),
    ("drive.js", JS, include_str!("../assets/drive.js")),
    ("replay.js", JS, include_str!("../assets/replay.js")),
    ("survey.js", JS, include_str!("../assets/survey.js")),
];

const HTML: &str = "text/html; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";

/// The asset called `name`: its content type and text.
pub fn get(name: &str) -> Option<(&'static str, &'static str)> {
    ASSETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|&(_, t, body)| (t, body))
}

#[cfg(test)]
mod tests {
    #[test]
    fn only_the_embedded_names_are_served() {
        assert!(super::get("drive.html").is_some());
        for bad in ["../Cargo.toml", "/etc/passwd", "drive.html/..", ""] {
            assert!(super::get(bad).is_none(), "{bad}");
        }
    }
}
