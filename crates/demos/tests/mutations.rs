//! A mutation test of the demonstrations reader (the fuzz target of issue 16, driven by
//! proptest because no nightly toolchain is at hand for `cargo fuzz`): a small valid
//! Parquet + sidecar pair is collected once, then its bytes and the sidecar's JSON structure
//! are mutated. The reader must never panic, and must return `Ok` only when the mutation left
//! the content unchanged; otherwise an error that names the file.
//!
//! A third family corrupts the data file *and* records the corrupt file's checksum in the
//! sidecar (what a careful forger does), which takes the Parquet decoder and the value checks
//! past the checksum: no panic, and whatever is accepted passes the value checks.

use nearmiss_demos::{collect, read_demos, sidecar_path, CollectConfig, Demos, Sidecar};
use nearmiss_scenarios::Scenario;
use proptest::prelude::*;
use serde_json::Value;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// The valid pair: (data bytes, sidecar text, what it reads as).
fn original() -> &'static (Vec<u8>, String, Demos) {
    static ORIGINAL: OnceLock<(Vec<u8>, String, Demos)> = OnceLock::new();
    ORIGINAL.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("nearmiss-demos-mut-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let out = d.join("orig.parquet");
        let s = Arc::new(Scenario::builtin("halting-car").unwrap().unwrap());
        // Two row groups (chunks of 64 episodes) so that the footer has several entries.
        let c = CollectConfig {
            chunk_episodes: 64,
            ..CollectConfig::new(1, 4, 70)
        };
        collect(&s, &c, None, &out, &|_| {}).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let side = std::fs::read_to_string(sidecar_path(&out)).unwrap();
        let demos = read_demos(&out).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
        (bytes, side, demos)
    })
}

/// A directory for one case (reused: cases run one after another within a test).
fn case_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nearmiss-demos-mut-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes the pair and reads it, turning a panic into a test failure with the case.
fn read_pair(dir: &Path, data: &[u8], sidecar: &[u8]) -> Result<Demos, String> {
    let path = dir.join("demos.parquet");
    std::fs::write(&path, data).unwrap();
    std::fs::write(sidecar_path(&path), sidecar).unwrap();
    match catch_unwind(AssertUnwindSafe(|| read_demos(&path))) {
        Ok(Ok(d)) => Ok(d),
        Ok(Err(e)) => {
            let msg = e.to_string();
            assert!(
                msg.contains("demos.parquet"),
                "the error does not name the file: {msg}"
            );
            Err(msg)
        }
        Err(p) => {
            let what = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("the reader panicked: {what}");
        }
    }
}

#[derive(Clone, Debug)]
enum ByteEdit {
    Flip { at: usize, mask: u8 },
    Truncate { keep: usize },
    Extend { tail: Vec<u8> },
    Overwrite { at: usize, with: Vec<u8> },
}

fn byte_edit() -> impl Strategy<Value = ByteEdit> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(at, mask)| ByteEdit::Flip { at, mask }),
        any::<usize>().prop_map(|keep| ByteEdit::Truncate { keep }),
        proptest::collection::vec(any::<u8>(), 1..64).prop_map(|tail| ByteEdit::Extend { tail }),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(at, with)| ByteEdit::Overwrite { at, with }),
    ]
}

fn apply(bytes: &[u8], e: &ByteEdit) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let n = b.len().max(1);
    match e {
        ByteEdit::Flip { at, mask } => b[at % n] ^= mask,
        ByteEdit::Truncate { keep } => b.truncate(keep % n),
        ByteEdit::Extend { tail } => b.extend(tail),
        ByteEdit::Overwrite { at, with } => {
            for (k, v) in with.iter().enumerate() {
                let i = (at + k) % n;
                b[i] = *v;
            }
        }
    }
    b
}

/// Structure mutations of the sidecar's JSON.
#[derive(Clone, Debug)]
enum JsonEdit {
    Delete(usize),
    Replace(usize, Value),
    DuplicateKey(usize),
    AddKey(String),
}

fn extreme() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        Just(Value::Bool(true)),
        Just(Value::from(u64::MAX)),
        Just(Value::from(i64::MIN)),
        Just(Value::from(-1)),
        Just(Value::from(0)),
        Just(Value::from(1e308)),
        Just(Value::from(-0.0)),
        Just(Value::from(0.5)),
        Just(Value::from(4_294_967_296u64)),
        Just(Value::from("")),
        Just(Value::from("x".repeat(300))),
        Just(Value::Array(vec![])),
        Just(serde_json::json!([1e308, -1e308])),
        Just(serde_json::json!({})),
        Just(serde_json::json!(["steer"])),
    ]
}

fn json_edit() -> impl Strategy<Value = JsonEdit> {
    prop_oneof![
        any::<usize>().prop_map(JsonEdit::Delete),
        (any::<usize>(), extreme()).prop_map(|(i, v)| JsonEdit::Replace(i, v)),
        any::<usize>().prop_map(JsonEdit::DuplicateKey),
        "[a-z_]{1,12}".prop_map(JsonEdit::AddKey),
    ]
}

/// Every (parent path, key or index) of the value, depth first.
fn slots(v: &Value, path: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Object(m) => {
            for (k, c) in m {
                path.push(Value::from(k.clone()));
                out.push(path.clone());
                slots(c, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                path.push(Value::from(i));
                out.push(path.clone());
                slots(c, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn parent_mut<'a>(root: &'a mut Value, path: &[Value]) -> &'a mut Value {
    let mut v = root;
    for p in path {
        v = match p {
            Value::String(k) => &mut v[k.as_str()],
            Value::Number(i) => &mut v[i.as_u64().unwrap() as usize],
            _ => unreachable!(),
        };
    }
    v
}

/// The sidecar text after `e` (a duplicated key is spliced into the text, since a JSON value
/// cannot hold one).
fn apply_json(text: &str, e: &JsonEdit) -> String {
    let mut root: Value = serde_json::from_str(text).unwrap();
    let mut all = Vec::new();
    slots(&root, &mut Vec::new(), &mut all);
    let pick = |i: usize| all[i % all.len()].clone();
    match e {
        JsonEdit::Delete(i) => {
            let p = pick(*i);
            let (last, parent) = p.split_last().unwrap();
            match (parent_mut(&mut root, parent), last) {
                (Value::Object(m), Value::String(k)) => {
                    m.remove(k);
                }
                (Value::Array(a), Value::Number(n)) => {
                    a.remove(n.as_u64().unwrap() as usize);
                }
                _ => unreachable!(),
            }
            root.to_string()
        }
        JsonEdit::Replace(i, v) => {
            *parent_mut(&mut root, &pick(*i)) = v.clone();
            root.to_string()
        }
        JsonEdit::DuplicateKey(i) => {
            let keys: Vec<(String, Value)> = root
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            let (k, _) = &keys[i % keys.len()];
            // Same key, another value of the same kind where there is one.
            let text = root.to_string();
            format!("{{\"{k}\":{},{}", Value::from(7), &text[1..])
        }
        JsonEdit::AddKey(k) => {
            root.as_object_mut()
                .unwrap()
                .insert(k.clone(), Value::from(1));
            root.to_string()
        }
    }
}

fn same_sidecar(text: &str) -> bool {
    let orig: Sidecar = serde_json::from_str(&original().1).unwrap();
    serde_json::from_str::<Sidecar>(text).is_ok_and(|s| s == orig)
}

/// Cases per property: 256 (well under a second each); `NEARMISS_MUTATION_CASES` runs more, for
/// a longer hunt.
fn cases() -> u32 {
    std::env::var("NEARMISS_MUTATION_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() })]

    /// Damaged data files are refused, unless the edit changed nothing.
    #[test]
    fn mutated_data_is_refused(e in byte_edit()) {
        let (data, side, _) = original();
        let mutated = apply(data, &e);
        let r = read_pair(&case_dir("data"), &mutated, side.as_bytes());
        if r.is_ok() {
            prop_assert!(mutated == *data, "accepted a changed data file: {e:?}");
        }
    }

    /// Sidecars with keys deleted, duplicated or added, values of the wrong type, extreme
    /// numbers: refused unless they still say exactly what the original says.
    #[test]
    fn mutated_sidecars_are_refused(e in json_edit()) {
        let (data, side, _) = original();
        let text = apply_json(side, &e);
        let r = read_pair(&case_dir("sidecar"), data, text.as_bytes());
        if r.is_ok() {
            prop_assert!(same_sidecar(&text), "accepted a changed sidecar: {e:?}\n{text}");
        }
    }

    /// Raw bytes of the sidecar flipped, cut or extended.
    #[test]
    fn mutated_sidecar_bytes_are_refused(e in byte_edit()) {
        let (data, side, _) = original();
        let text = apply(side.as_bytes(), &e);
        let r = read_pair(&case_dir("sidecar-bytes"), data, &text);
        if r.is_ok() {
            prop_assert!(std::str::from_utf8(&text).is_ok_and(same_sidecar), "{e:?}");
        }
    }

    /// Corrupt data with a matching checksum: no panic from the decoder, and anything accepted
    /// passes the value checks (actions in bounds, observations finite).
    #[test]
    fn forged_checksums_do_not_crash_the_decoder(e in byte_edit()) {
        use sha2::Digest;
        let (data, side, _) = original();
        let mutated = apply(data, &e);
        let mut v: Value = serde_json::from_str(side).unwrap();
        v["data"] = serde_json::json!({
            "bytes": mutated.len(),
            "sha256": nearmiss_demos::sha256_hex(&sha2::Sha256::digest(&mutated)),
        });
        if let Ok(d) = read_pair(&case_dir("forged"), &mutated, v.to_string().as_bytes()) {
            let a = &d.sidecar.action;
            for r in 0..d.rows() {
                prop_assert!(d.observation(r).iter().all(|x| x.is_finite()));
                let [s, u] = d.action(r);
                prop_assert!((a.low[0] as f32..=a.high[0] as f32).contains(&s));
                prop_assert!((a.low[1] as f32..=a.high[1] as f32).contains(&u));
            }
        }
    }
}

/// The unmutated pair reads (the properties above would pass vacuously otherwise).
#[test]
fn the_original_pair_reads() {
    let (data, side, demos) = original();
    let d = read_pair(&case_dir("orig"), data, side.as_bytes()).unwrap();
    assert_eq!(&d, demos);
    assert!(demos.rows() > 100);
}

/// Found by `mutated_sidecars_are_refused`: a duplicated key was accepted (the last one won),
/// so the sidecar said two things at once.
#[test]
fn a_sidecar_with_a_duplicated_key_is_refused() {
    let (data, side, _) = original();
    // (7 is of the right type for each, so only the duplication is wrong.)
    for key in ["seed", "rows", "episodes", "mode_index"] {
        let text = format!("{{\"{key}\":7,{}", &side.trim_start()[1..]);
        let e = read_pair(&case_dir("duplicate"), data, text.as_bytes()).unwrap_err();
        assert!(e.contains(&format!("duplicate field `{key}`")), "{e}");
    }
}

/// Found by `forged_checksums_do_not_crash_the_decoder`: flipping a byte of a page header
/// (here: every byte from 5.5 kB to 4.8 kB before the end, among the last pages' headers, as
/// whole-byte and top-bit flips) behind a forged checksum made the Parquet crate panic ("Num of bytes exceed
/// MAX_VLQ_BYTE_LEN"); the reader now reports the file as corrupt.
#[test]
fn page_header_flips_behind_a_forged_checksum_do_not_panic() {
    use sha2::Digest;
    let (data, side, _) = original();
    let dir = case_dir("headers");
    let mut undecodable = 0;
    // The panic is caught, but the hook would print hundreds of messages: silence it here.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for at in data.len().saturating_sub(5500)..data.len().saturating_sub(4800) {
        for mask in [0xFFu8, 0x80] {
            let mut m = data.clone();
            m[at] ^= mask;
            let mut v: Value = serde_json::from_str(side).unwrap();
            v["data"] = serde_json::json!({
                "bytes": m.len(),
                "sha256": nearmiss_demos::sha256_hex(&sha2::Sha256::digest(&m)),
            });
            let path = dir.join("demos.parquet");
            std::fs::write(&path, &m).unwrap();
            std::fs::write(sidecar_path(&path), v.to_string()).unwrap();
            match catch_unwind(AssertUnwindSafe(|| read_demos(&path))) {
                Err(_) => {
                    std::panic::set_hook(hook);
                    panic!("the reader panicked on byte {at} ^ {mask:#x}");
                }
                Ok(Err(nearmiss_demos::DemosError::Undecodable { .. })) => undecodable += 1,
                Ok(_) => {}
            }
        }
    }
    std::panic::set_hook(hook);
    assert!(
        undecodable > 0,
        "no flip reached the decoder's panic; move the window"
    );
}
