//! Font, colours and display names shared by every figure.

use std::sync::OnceLock;

use ab_glyph::FontRef;
use plotters::style::{FontStyle, RGBColor};

use crate::output::FigureError;

/// DejaVu Sans 2.37 (Debian's `fonts-dejavu-core`), licence in `fonts/LICENSE-DejaVu.txt`.
static DEJAVU_SANS: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// The font family every figure uses. The bundled font is registered under this name (and
/// under plotters' default `sans-serif`); SVG files name it as their `font-family`, so a viewer
/// uses DejaVu Sans if installed and its own sans-serif font otherwise.
pub(crate) const FONT: &str = "DejaVu Sans, sans-serif";

/// The bundled font, parsed, for the PNG text renderer ([`crate::raster`]).
pub(crate) fn font() -> Result<FontRef<'static>, FigureError> {
    FontRef::try_from_slice(DEJAVU_SANS).map_err(|_| FigureError::Font)
}

/// Registers the bundled font with plotters' `ab_glyph` text support (used for the text-size
/// estimates of the SVG backend) once per process, and returns it parsed for the PNG backend.
/// No system font is needed.
pub(crate) fn ensure_font() -> Result<FontRef<'static>, FigureError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        [FONT, "sans-serif"].iter().all(|name| {
            plotters::style::register_font(name, FontStyle::Normal, DEJAVU_SANS).is_ok()
        })
    });
    if ok {
        font()
    } else {
        Err(FigureError::Font)
    }
}

/// Colours of the five methods of the study (and of the two modes named like them).
const KNOWN: [(&str, RGBColor, &str); 5] = [
    ("hreil", RGBColor(31, 119, 180), "H-ReIL"),
    ("il", RGBColor(255, 127, 14), "IL"),
    ("aggressive", RGBColor(214, 39, 40), "Aggressive"),
    ("timid", RGBColor(44, 160, 44), "Timid"),
    ("random", RGBColor(148, 103, 189), "Random"),
];

/// Further colours for names outside [`KNOWN`], chosen to stay apart from those five and from
/// the greys and black used for ado cars, buildings and markers.
const EXTRA: [RGBColor; 6] = [
    RGBColor(140, 86, 75),   // brown
    RGBColor(227, 119, 194), // pink
    RGBColor(188, 189, 34),  // olive
    RGBColor(0, 128, 128),   // teal
    RGBColor(230, 171, 2),   // gold
    RGBColor(120, 28, 129),  // plum
];

/// Lower-case and drop everything but letters and digits: `H-ReIL` → `hreil`.
fn normalise(name: &str) -> String {
    name.chars()
        .filter(|c| c.is_alphanumeric())
        .flat_map(char::to_lowercase)
        .collect()
}

fn known(name: &str) -> Option<(RGBColor, &'static str)> {
    let n = normalise(name);
    KNOWN
        .iter()
        .find(|(k, _, _)| *k == n)
        .map(|(_, c, d)| (*c, *d))
}

/// FNV-1a of the normalised name: picks an unknown name's first-choice palette colour, so the
/// same name gets the same colour in every figure, whatever order names come in.
fn name_hash(name: &str) -> u64 {
    normalise(name).bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The colour a method (or mode) name gets in every figure, as `(red, green, blue)`:
/// `hreil` blue, `il` orange, `aggressive` red, `timid` green, `random` purple (case and
/// punctuation ignored, so `H-ReIL` is `hreil`); any other name a colour from a further palette
/// chosen by a hash of the name (within one figure a clash is moved to a free colour).
pub fn method_colour(name: &str) -> (u8, u8, u8) {
    let c = known(name).map_or_else(|| EXTRA[extra_index(name)], |(c, _)| c);
    (c.0, c.1, c.2)
}

fn extra_index(name: &str) -> usize {
    // The modulus keeps the value below EXTRA.len(), so the cast cannot truncate.
    (name_hash(name) % EXTRA.len() as u64) as usize
}

/// How a method (or mode) name is written in legends and labels: the paper's spelling for the
/// five known methods (`H-ReIL`, `IL`, `Aggressive`, `Timid`, `Random`), any other name as given.
pub fn display_name(name: &str) -> String {
    known(name).map_or_else(|| name.to_string(), |(_, d)| d.to_string())
}

/// Colours for the names of one figure: known names keep their colour; an unknown name takes
/// its hashed palette colour unless another name of this figure already has it, then the next
/// free one (if all are taken, colours repeat).
pub(crate) fn assign_colours<S: AsRef<str>>(names: &[S]) -> Vec<RGBColor> {
    let mut used: Vec<RGBColor> = names
        .iter()
        .filter_map(|n| known(n.as_ref()).map(|(c, _)| c))
        .collect();
    let mut seen: Vec<(String, RGBColor)> = Vec::new();
    names
        .iter()
        .map(|n| {
            let n = n.as_ref();
            if let Some((c, _)) = known(n) {
                return c;
            }
            let key = normalise(n);
            if let Some((_, c)) = seen.iter().find(|(k, _)| *k == key) {
                return *c;
            }
            let start = extra_index(n);
            let c = (0..EXTRA.len())
                .map(|i| EXTRA[(start + i) % EXTRA.len()])
                .find(|c| !used.contains(c))
                .unwrap_or(EXTRA[start]);
            used.push(c);
            seen.push((key, c));
            c
        })
        .collect()
}

/// `cross-traffic` → `Cross Traffic`; anything not in lower kebab/snake case is kept as given.
pub(crate) fn title_case(name: &str) -> String {
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
    if !plain {
        return name.to_string();
    }
    name.split(['-', '_'])
        .filter(|w| !w.is_empty())
        .map(|w| {
            let mut cs = w.chars();
            match cs.next() {
                Some(f) => f.to_ascii_uppercase().to_string() + cs.as_str(),
                None => String::new(),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_methods_have_fixed_colours_and_names() {
        assert_eq!(method_colour("timid"), (44, 160, 44));
        assert_eq!(method_colour("aggressive"), (214, 39, 40));
        assert_eq!(method_colour("H-ReIL"), method_colour("hreil"));
        assert_eq!(display_name("hreil"), "H-ReIL");
        assert_eq!(display_name("my-method"), "my-method");
    }

    #[test]
    fn unknown_names_get_distinct_stable_colours() {
        let names = ["hreil", "alpha", "beta", "gamma", "delta", "alpha"];
        let cs = assign_colours(&names);
        assert_eq!(cs[1], cs[5], "same name, same colour");
        for i in 1..5 {
            for j in (i + 1)..5 {
                assert_ne!(cs[i], cs[j], "{} vs {}", names[i], names[j]);
            }
            assert!(!KNOWN.iter().any(|(_, c, _)| *c == cs[i]));
        }
        // Order does not matter for a name without clashes.
        let alone = assign_colours(&["alpha"]);
        let (r, g, b) = method_colour("alpha");
        assert_eq!(alone[0], RGBColor(r, g, b));
    }

    #[test]
    fn many_unknown_names_do_not_panic() {
        let names: Vec<String> = (0..40).map(|i| format!("m{i}")).collect();
        assert_eq!(assign_colours(&names).len(), 40);
    }

    #[test]
    fn titles() {
        assert_eq!(title_case("cross-traffic"), "Cross Traffic");
        assert_eq!(title_case("unprotected_turn"), "Unprotected Turn");
        assert_eq!(title_case("Merge (CARLA)"), "Merge (CARLA)");
        assert_eq!(title_case(""), "");
    }

    #[test]
    fn font_registers() {
        ensure_font().expect("bundled font");
    }
}
