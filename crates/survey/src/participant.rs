//! What each participant gets: an id, an order of the items, a completion code.
//!
//! The order is a pure function of (survey seed, survey id, participant id), so a server that
//! restarts shows a returning participant the same order, and [`crate::Progress::next`] (an
//! index into it) stays meaningful. The completion code is a pure function of (secret,
//! participant id): the server need not store it to check it, and a participant cannot forge
//! one without the secret.

use std::fmt;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::design::{is_item_id, Survey};

/// A participant's id: 1–64 characters of `[A-Za-z0-9_-]` (safe in URLs, file names, CSV).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ParticipantId(String);

/// A string that is not a valid [`ParticipantId`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("participant id {0:?} must be 1-64 characters of A-Z, a-z, 0-9, '_' and '-'")]
pub struct BadParticipantId(pub String);

impl ParticipantId {
    /// Checks `s` against `[A-Za-z0-9_-]{1,64}`.
    pub fn parse(s: &str) -> Result<Self, BadParticipantId> {
        if is_item_id(s) {
            Ok(ParticipantId(s.to_string()))
        } else {
            Err(BadParticipantId(s.to_string()))
        }
    }

    /// A new random id of 20 characters from the operating system's randomness. Ids identify
    /// people, they are not results, so they need not be reproducible; everything derived from
    /// them (the order, the code) is.
    pub fn random() -> Self {
        const ALPHABET: &[u8; 32] = b"abcdefghijkmnpqrstuvwxyz23456789";
        let mut rng = rand::rng();
        let id = (0..20)
            .map(|_| char::from(ALPHABET[rng.random_range(0..ALPHABET.len())]))
            .collect();
        ParticipantId(id)
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for ParticipantId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl TryFrom<String> for ParticipantId {
    type Error = BadParticipantId;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        ParticipantId::parse(&s)
    }
}

impl From<ParticipantId> for String {
    fn from(p: ParticipantId) -> String {
        p.0
    }
}

/// The id of an item (a trajectory or an attention check) of a survey.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ItemId(pub String);

impl ItemId {
    /// The id as text ([`Survey::item`] finds the item).
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for ItemId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Length of a completion code.
pub const CODE_LENGTH: usize = 10;

/// Upper-case letters and digits without the look-alikes 0/O and 1/I: 32 symbols, so each is
/// 5 bits of a hash byte with no bias.
const CODE_ALPHABET: &[u8; 32] = b"ABCDEFGHJKLMNPQRSTUVWXYZ23456789";

impl Survey {
    /// The items in the order `participant` sees them: the trajectories shuffled
    /// (Fisher–Yates), then each attention check inserted at a random position that is never
    /// the first, all drawn from one ChaCha8 stream seeded by SHA-256 of (survey seed, survey
    /// id, participant id). The same participant always gets the same order.
    pub fn order(&self, participant: &ParticipantId) -> Vec<ItemId> {
        let mut rng = ChaCha8Rng::from_seed(order_seed(self.seed, &self.id, participant));
        let mut items: Vec<ItemId> = self
            .trajectories
            .iter()
            .map(|t| ItemId(t.id.clone()))
            .collect();
        // Draws are made over u64 ranges so that the stream of draws is the same on 32- and
        // 64-bit platforms.
        for i in (1..items.len()).rev() {
            let j = rng.random_range(0..=i as u64) as usize;
            items.swap(i, j);
        }
        for a in &self.attention_checks {
            // Positions 1..=len: after at least one item, possibly last. With no trajectory
            // (an invalid survey) the check goes first rather than panicking.
            let at = if items.is_empty() {
                0
            } else {
                rng.random_range(1..=items.len() as u64) as usize
            };
            items.insert(at, ItemId(a.id.clone()));
        }
        items
    }

    /// The code `participant` gets on completing the survey: [`CODE_LENGTH`] upper-case
    /// letters and digits from SHA-256 of (secret, participant id). Deterministic, so the
    /// server can recompute it to check what a participant reports.
    pub fn completion_code(&self, participant: &ParticipantId) -> String {
        let mut h = Sha256::new();
        for part in [
            b"nearmiss-survey-code".as_slice(),
            self.secret.as_bytes(),
            participant.as_str().as_bytes(),
        ] {
            h.update((part.len() as u64).to_le_bytes());
            h.update(part);
        }
        h.finalize()
            .iter()
            .take(CODE_LENGTH)
            .map(|b| char::from(CODE_ALPHABET[usize::from(b & 31)]))
            .collect()
    }
}

/// SHA-256 of the length-prefixed (purpose, seed, survey id, participant id): a hash, never an
/// offset, so no two (survey, participant) pairs share a stream.
fn order_seed(seed: u64, survey: &str, participant: &ParticipantId) -> [u8; 32] {
    let mut h = Sha256::new();
    for part in [
        b"nearmiss-survey-order".as_slice(),
        &seed.to_le_bytes(),
        survey.as_bytes(),
        participant.as_str().as_bytes(),
    ] {
        h.update((part.len() as u64).to_le_bytes());
        h.update(part);
    }
    h.finalize().into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::tests::sample;

    fn pid(s: &str) -> ParticipantId {
        ParticipantId::parse(s).unwrap()
    }

    #[test]
    fn participant_ids_are_checked() {
        assert!(ParticipantId::parse("A_b-9").is_ok());
        for bad in ["", "a b", "é", "a/b", &"x".repeat(65)] {
            assert!(ParticipantId::parse(bad).is_err(), "{bad:?}");
        }
        let r = ParticipantId::random();
        assert_eq!(ParticipantId::parse(r.as_str()).unwrap(), r);
        assert_ne!(ParticipantId::random(), r);
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<ParticipantId>(&json).unwrap(), r);
        assert!(serde_json::from_str::<ParticipantId>("\"a b\"").is_err());
    }

    #[test]
    fn order_is_a_deterministic_permutation_with_checks_never_first() {
        let s = sample(&["hreil", "il", "aggressive", "timid"], 18);
        let mut all: Vec<String> = s.items().map(|i| i.id().to_string()).collect();
        all.sort();
        for k in 0..200 {
            let p = pid(&format!("p{k}"));
            let order = s.order(&p);
            assert_eq!(order, s.order(&p), "same participant, same order");
            let mut ids: Vec<String> = order.iter().map(|i| i.0.clone()).collect();
            ids.sort();
            assert_eq!(ids, all, "a permutation of the items");
            assert!(
                !order[0].0.starts_with('a'),
                "an attention check came first"
            );
        }
    }

    #[test]
    fn participants_and_surveys_get_different_orders() {
        let s = sample(&["hreil", "il", "aggressive", "timid"], 18);
        let a = s.order(&pid("alice"));
        assert_ne!(a, s.order(&pid("bob")));
        let mut other = s.clone();
        other.seed += 1;
        assert_ne!(a, other.order(&pid("alice")));
        let mut renamed = s.clone();
        renamed.id = "merge-5004".into();
        assert_ne!(a, renamed.order(&pid("alice")));
    }

    #[test]
    fn order_is_pinned() {
        // A fixed expectation: a change to the draws (rand's algorithms, the seed hash) would
        // reshuffle running surveys' participants, and must be noticed.
        let s = sample(&["hreil", "il"], 2);
        let order: Vec<String> = s.order(&pid("alice")).into_iter().map(|i| i.0).collect();
        assert_eq!(order, PINNED);
    }
    const PINNED: [&str; 6] = ["t02", "a2", "t01", "t03", "t04", "a1"];

    #[test]
    fn attention_checks_land_everywhere_but_first() {
        let s = sample(&["hreil"], 3);
        let mut positions = [0usize; 5];
        for k in 0..400 {
            let order = s.order(&pid(&format!("p{k}")));
            let at = order.iter().position(|i| i.0 == "a1").unwrap();
            positions[at] += 1;
        }
        assert_eq!(positions[0], 0);
        assert!(positions[1..].iter().all(|&n| n > 20), "{positions:?}");
    }

    #[test]
    fn completion_codes() {
        let s = sample(&["hreil"], 1);
        let c = s.completion_code(&pid("alice"));
        assert_eq!(c.len(), CODE_LENGTH);
        assert!(c
            .bytes()
            .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit()));
        assert_eq!(c, s.completion_code(&pid("alice")));
        assert_ne!(c, s.completion_code(&pid("bob")));
        let mut other = s.clone();
        other.secret = "ffeeddccbbaa99887766554433221100".into();
        assert_ne!(c, other.completion_code(&pid("alice")));
    }
}
