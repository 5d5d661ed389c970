//! The survey file (`survey.json`): what is shown, in which items, on which scale.
//!
//! `nearmiss survey make` writes it, the web server reads it, the store records its
//! [`Survey::design_hash`] and the analysis reads the methods of its trajectories. Unknown
//! fields are refused, so a misspelt key is an error rather than a silently missing value.

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The value of [`Survey::format`].
pub const FORMAT: &str = "nearmiss-survey";
/// The value of [`Survey::format_version`] this crate reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// A user study: trajectories of several methods rated on a Likert scale, with attention checks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Survey {
    /// Always [`FORMAT`] (`"nearmiss-survey"`).
    pub format: String,
    /// Always [`FORMAT_VERSION`] (1).
    pub format_version: u32,
    /// The survey's name, e.g. `merge-5003`: 1–64 characters of `[a-z0-9-]`. The store refuses
    /// a database made for another id.
    pub id: String,
    /// The scenario the trajectories were recorded in (e.g. `merge`).
    pub scenario: String,
    /// Master seed of the per-participant order draws ([`Survey::order`]).
    pub seed: u64,
    /// Title shown on every page.
    pub title: String,
    /// Plain text shown on the consent page.
    pub consent: String,
    /// Plain text shown before the first item.
    pub instructions: String,
    /// The question asked of every trajectory, e.g. "How good is this driving?".
    pub question: String,
    /// The rating scale (the paper's: 1–7).
    pub scale: Scale,
    /// The recorded trajectories to rate (the paper: 18 of each of four methods).
    pub trajectories: Vec<Trajectory>,
    /// Attention checks mixed among the trajectories ([`Survey::order`]); a participant who
    /// fails one is excluded from the analysis.
    pub attention_checks: Vec<AttentionCheck>,
    /// Hex, random per survey ([`generate_secret`]); completion codes derive from it. Never
    /// sent to participants.
    pub secret: String,
}

/// A Likert scale from `min` to `max` (integers, both included).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scale {
    /// Lowest rating (the paper: 1).
    pub min: u8,
    /// Highest rating (the paper: 7).
    pub max: u8,
    /// Label of `min`, e.g. "Very bad".
    pub low_label: String,
    /// Label of `max`, e.g. "Very good".
    pub high_label: String,
}

impl Scale {
    /// The paper's scale: 1 ("Very bad") to 7 ("Very good").
    pub fn likert7() -> Self {
        Scale {
            min: 1,
            max: 7,
            low_label: "Very bad".into(),
            high_label: "Very good".into(),
        }
    }

    /// Whether `rating` is on the scale.
    pub fn contains(&self, rating: i64) -> bool {
        (i64::from(self.min)..=i64::from(self.max)).contains(&rating)
    }
}

/// One recorded trajectory to rate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// Item id, e.g. `t01`: 1–64 characters of `[A-Za-z0-9_-]`, unique among all items.
    pub id: String,
    /// The method that drove it, e.g. `hreil`, `il`, `aggressive`, `timid`. The analysis
    /// compares [`HREIL`] against every other method.
    pub method: String,
    /// The evaluation episode it was recorded in.
    pub episode: u64,
    /// The recording, relative to the survey file's directory (no `..`, not absolute, so a
    /// server cannot be made to serve files outside it).
    pub recording: String,
}

/// A question with a known answer, to find participants who answer without reading.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttentionCheck {
    /// Item id, e.g. `a1` (same rules as [`Trajectory::id`]).
    pub id: String,
    /// What is shown instead of a trajectory, e.g. "To show you are paying attention, choose 2."
    pub prompt: String,
    /// The rating that passes.
    pub expected: u8,
}

/// The method name the analysis compares every other method against.
pub const HREIL: &str = "hreil";

/// Whether an item is a trajectory or an attention check (stored as `trajectory` or
/// `attention`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ItemKind {
    /// A trajectory to rate.
    Trajectory,
    /// An attention check.
    Attention,
}

impl ItemKind {
    /// `"trajectory"` or `"attention"`, as stored and exported.
    pub fn as_str(self) -> &'static str {
        match self {
            ItemKind::Trajectory => "trajectory",
            ItemKind::Attention => "attention",
        }
    }

    /// The inverse of [`ItemKind::as_str`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "trajectory" => Some(ItemKind::Trajectory),
            "attention" => Some(ItemKind::Attention),
            _ => None,
        }
    }
}

/// One item of a survey, borrowed from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Item<'a> {
    /// A trajectory to rate.
    Trajectory(&'a Trajectory),
    /// An attention check.
    Attention(&'a AttentionCheck),
}

impl<'a> Item<'a> {
    /// The item's id.
    pub fn id(&self) -> &'a str {
        match self {
            Item::Trajectory(t) => &t.id,
            Item::Attention(a) => &a.id,
        }
    }

    /// The item's kind.
    pub fn kind(&self) -> ItemKind {
        match self {
            Item::Trajectory(_) => ItemKind::Trajectory,
            Item::Attention(_) => ItemKind::Attention,
        }
    }
}

/// What went wrong reading, checking or writing a survey file.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The survey file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a survey in JSON (serde_json's line and column, 1-based).
    #[error("{}:{line}:{column}: {message} (expected a survey file as written by `nearmiss survey make`)", path.display())]
    Parse {
        /// The survey file.
        path: PathBuf,
        /// Line of the problem.
        line: usize,
        /// Column of the problem.
        column: usize,
        /// What serde_json found wrong.
        message: String,
    },
    /// The survey parsed but breaks a rule; every broken rule is listed.
    #[error("{}invalid survey: {}", path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default(), problems.join("; "))]
    Invalid {
        /// The survey file, when it came from one.
        path: Option<PathBuf>,
        /// Each broken rule, saying what is expected.
        problems: Vec<String>,
    },
    /// Serialising the survey failed (a bug: every survey serialises).
    #[error("could not serialise the survey: {0}")]
    Serialize(serde_json::Error),
    /// The file could not be written.
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
}

impl DesignError {
    /// Whether the user can fix it (exit 2): a missing or unreadable file, bad JSON, a broken
    /// rule, an unusable output path. A full disk or a serialisation bug is ours (exit 1).
    pub fn is_user_error(&self) -> bool {
        match self {
            DesignError::Read { source, .. } => nearmiss_output::io_is_user_error(source),
            DesignError::Parse { .. } | DesignError::Invalid { .. } => true,
            DesignError::Serialize(_) => false,
            DesignError::Write(e) => e.is_user_error(),
        }
    }
}

impl Survey {
    /// Reads and validates a survey file.
    pub fn load(path: &Path) -> Result<Survey, DesignError> {
        let text = std::fs::read_to_string(path).map_err(|source| DesignError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let survey: Survey = serde_json::from_str(&text).map_err(|e| {
            // serde_json appends " at line L column C"; the position is given separately.
            let full = e.to_string();
            let message = match full.rfind(" at line ") {
                Some(i) => full[..i].to_string(),
                None => full,
            };
            DesignError::Parse {
                path: path.to_path_buf(),
                line: e.line(),
                column: e.column(),
                message,
            }
        })?;
        survey.validate().map_err(|e| match e {
            DesignError::Invalid { problems, .. } => DesignError::Invalid {
                path: Some(path.to_path_buf()),
                problems,
            },
            other => other,
        })?;
        Ok(survey)
    }

    /// Validates and writes the survey atomically as pretty JSON. An invalid survey is not
    /// written.
    pub fn save(&self, path: &Path) -> Result<(), DesignError> {
        self.validate()?;
        let mut bytes = serde_json::to_vec_pretty(self).map_err(DesignError::Serialize)?;
        bytes.push(b'\n');
        nearmiss_output::write(path, &bytes)?;
        Ok(())
    }

    /// Checks every rule: format and version, ids unique and well-formed, methods non-empty,
    /// recordings relative, the scale `min < max`, expected answers on the scale, at least one
    /// trajectory, the secret hex of at least 128 bits. Lists every broken rule at once.
    pub fn validate(&self) -> Result<(), DesignError> {
        let mut problems = Vec::new();
        if self.format != FORMAT {
            problems.push(format!("format is {:?}, expected {FORMAT:?}", self.format));
        }
        if self.format_version != FORMAT_VERSION {
            problems.push(format!(
                "format_version is {}, this version of nearmiss reads {FORMAT_VERSION}",
                self.format_version
            ));
        }
        if !is_survey_id(&self.id) {
            problems.push(format!(
                "id {:?} must be 1-64 characters of a-z, 0-9 and '-'",
                self.id
            ));
        }
        if self.scale.min >= self.scale.max {
            problems.push(format!(
                "scale min ({}) must be below max ({})",
                self.scale.min, self.scale.max
            ));
        }
        if self.trajectories.is_empty() {
            problems.push("at least one trajectory is needed".into());
        }
        let mut seen = HashSet::new();
        for id in self.items().map(|i| i.id()) {
            if !is_item_id(id) {
                problems.push(format!(
                    "item id {id:?} must be 1-64 characters of A-Z, a-z, 0-9, '_' and '-'"
                ));
            }
            if !seen.insert(id) {
                problems.push(format!("item id {id:?} is used more than once"));
            }
        }
        for t in &self.trajectories {
            if t.method.trim().is_empty() || t.method.chars().any(char::is_control) {
                problems.push(format!(
                    "trajectory {:?} needs a method name (e.g. \"hreil\"), without control characters",
                    t.id
                ));
            }
            if !is_relative_inside(&t.recording) {
                problems.push(format!(
                    "trajectory {:?}: recording {:?} must be a relative path without '..'",
                    t.id, t.recording
                ));
            }
        }
        for a in &self.attention_checks {
            if !self.scale.contains(i64::from(a.expected)) {
                problems.push(format!(
                    "attention check {:?} expects {}, outside the scale {}-{}",
                    a.id, a.expected, self.scale.min, self.scale.max
                ));
            }
        }
        if self.secret.len() < 32
            || !self.secret.len().is_multiple_of(2)
            || !self.secret.bytes().all(|b| b.is_ascii_hexdigit())
        {
            problems.push(
                "secret must be at least 32 hex digits (an even number); `nearmiss survey make` generates one"
                    .into(),
            );
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(DesignError::Invalid {
                path: None,
                problems,
            })
        }
    }

    /// Every item: the trajectories in file order, then the attention checks.
    pub fn items(&self) -> impl Iterator<Item = Item<'_>> {
        self.trajectories
            .iter()
            .map(Item::Trajectory)
            .chain(self.attention_checks.iter().map(Item::Attention))
    }

    /// The item with this id, if the survey has one.
    pub fn item(&self, id: &str) -> Option<Item<'_>> {
        self.items().find(|i| i.id() == id)
    }

    /// How many items each participant answers (trajectories and attention checks).
    pub fn item_count(&self) -> usize {
        self.trajectories.len() + self.attention_checks.len()
    }

    /// The methods of the trajectories: [`HREIL`] first if present, then the others in the
    /// order they first appear in the file.
    pub fn methods(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        if self.trajectories.iter().any(|t| t.method == HREIL) {
            out.push(HREIL.to_string());
        }
        for t in &self.trajectories {
            if !out.contains(&t.method) {
                out.push(t.method.clone());
            }
        }
        out
    }

    /// SHA-256 (hex) of what answers depend on: id, seed, secret, the scale's bounds, and each
    /// item's id, method, episode and expected answer. Texts, labels and recordings' paths are
    /// left out, so a typo can be fixed while a survey runs; changing anything hashed would
    /// reshuffle participants' orders, invalidate codes or mislabel answers, so the store
    /// refuses a database made with another hash.
    pub fn design_hash(&self) -> String {
        let mut h = Sha256::new();
        let mut field = |bytes: &[u8]| {
            // Length-prefixed, so that no two different designs hash the same bytes.
            h.update((bytes.len() as u64).to_le_bytes());
            h.update(bytes);
        };
        field(b"nearmiss-survey-design-1");
        field(self.id.as_bytes());
        field(&self.seed.to_le_bytes());
        field(self.secret.as_bytes());
        field(&[self.scale.min, self.scale.max]);
        for t in &self.trajectories {
            field(b"t");
            field(t.id.as_bytes());
            field(t.method.as_bytes());
            field(&t.episode.to_le_bytes());
        }
        for a in &self.attention_checks {
            field(b"a");
            field(a.id.as_bytes());
            field(&[a.expected]);
        }
        hex(&h.finalize())
    }
}

/// A new random secret for [`Survey::secret`]: 32 bytes as 64 hex digits, from the operating
/// system's randomness (a secret is not a result: nothing is reproduced from it but codes,
/// and those are recomputed from the stored secret).
pub fn generate_secret() -> String {
    use rand::RngExt;
    let bytes: [u8; 32] = rand::rng().random();
    hex(&bytes)
}

/// Lower-case hex of `bytes`.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn is_survey_id(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

/// `[A-Za-z0-9_-]{1,64}`: item and participant ids.
pub(crate) fn is_item_id(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

fn is_relative_inside(path: &str) -> bool {
    let p = Path::new(path);
    !path.is_empty()
        && p.components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A valid survey: `per_method` trajectories of each method, and two attention checks.
    pub(crate) fn sample(methods: &[&str], per_method: usize) -> Survey {
        let mut trajectories = Vec::new();
        for m in methods {
            for k in 0..per_method {
                let n = trajectories.len() + 1;
                trajectories.push(Trajectory {
                    id: format!("t{n:02}"),
                    method: (*m).to_string(),
                    episode: k as u64,
                    recording: format!("recordings/{m}-{k}.json"),
                });
            }
        }
        Survey {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            id: "merge-5003".into(),
            scenario: "merge".into(),
            seed: 5003,
            title: "Rate the driving".into(),
            consent: "You agree to take part.".into(),
            instructions: "Watch each clip, then rate it.".into(),
            question: "How good is this driving?".into(),
            scale: Scale::likert7(),
            trajectories,
            attention_checks: vec![
                AttentionCheck {
                    id: "a1".into(),
                    prompt: "To show you are paying attention, choose 2.".into(),
                    expected: 2,
                },
                AttentionCheck {
                    id: "a2".into(),
                    prompt: "To show you are paying attention, choose 6.".into(),
                    expected: 6,
                },
            ],
            secret: "00112233445566778899aabbccddeeff".into(),
        }
    }

    fn problems(s: &Survey) -> Vec<String> {
        match s.validate() {
            Ok(()) => Vec::new(),
            Err(DesignError::Invalid { problems, .. }) => problems,
            Err(e) => panic!("unexpected {e}"),
        }
    }

    #[test]
    fn a_sample_is_valid_and_round_trips() {
        let s = sample(&["aggressive", "hreil", "il", "timid"], 18);
        assert_eq!(problems(&s), Vec::<String>::new());
        assert_eq!(s.item_count(), 74);
        assert_eq!(s.methods(), ["hreil", "aggressive", "il", "timid"]);
        let dir =
            std::env::temp_dir().join(format!("nearmiss-survey-design-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("survey.json");
        s.save(&path).unwrap();
        assert_eq!(Survey::load(&path).unwrap(), s);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_broken_rule_is_listed() {
        let mut s = sample(&["hreil"], 2);
        s.format = "other".into();
        s.format_version = 2;
        s.id = "Merge 5003".into();
        s.scale.min = 7;
        s.trajectories[1].id = "t01".into();
        s.trajectories[0].method = " ".into();
        s.trajectories[0].recording = "../secret".into();
        s.attention_checks[0].id = "a 1".into();
        s.attention_checks[1].expected = 9;
        s.secret = "xyz".into();
        let p = problems(&s);
        // 11: the ten changes, and a1's 2 is now off the 7-7 scale too.
        assert_eq!(p.len(), 11, "{p:#?}");
        let err = s.validate().unwrap_err();
        assert!(err.is_user_error());
        assert!(err.to_string().contains("used more than once"), "{err}");
        s.trajectories.clear();
        assert!(problems(&s)
            .iter()
            .any(|p| p.contains("at least one trajectory")));
    }

    #[test]
    fn parse_errors_name_file_line_and_column() {
        let dir =
            std::env::temp_dir().join(format!("nearmiss-survey-parse-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("survey.json");
        std::fs::write(
            &path,
            "{\n  \"format\": \"nearmiss-survey\",\n  \"colour\": 1\n}\n",
        )
        .unwrap();
        let err = Survey::load(&path).unwrap_err();
        match &err {
            DesignError::Parse {
                line,
                column,
                message,
                ..
            } => {
                assert_eq!(*line, 3, "{err}");
                assert!(*column > 1, "{err}");
                assert!(message.contains("colour"), "{err}");
            }
            other => panic!("expected a parse error, got {other}"),
        }
        assert!(err.to_string().contains("survey.json:3:"), "{err}");
        assert!(err.is_user_error());
        let missing = Survey::load(&dir.join("nope.json")).unwrap_err();
        assert!(missing.is_user_error() && missing.to_string().contains("nope.json"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn design_hash_ignores_texts_but_not_items() {
        let s = sample(&["hreil", "il"], 3);
        let mut texts = s.clone();
        texts.title = "Another title".into();
        texts.trajectories[0].recording = "moved/clip.json".into();
        assert_eq!(s.design_hash(), texts.design_hash());
        let mut items = s.clone();
        items.trajectories[0].method = "il".into();
        assert_ne!(s.design_hash(), items.design_hash());
        let mut seed = s.clone();
        seed.seed += 1;
        assert_ne!(s.design_hash(), seed.design_hash());
    }

    #[test]
    fn secrets_are_long_hex_and_differ() {
        let (a, b) = (generate_secret(), generate_secret());
        assert_eq!(a.len(), 64);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
