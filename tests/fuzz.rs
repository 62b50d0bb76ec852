//! Mutation fuzzing of every preset's loader: the registered scenes
//! (`envs/*/scene.toml` as written, expanded to every key, and with the model
//! inlined and every optional table present) and the model presets
//! (`envs/models/*.toml`, as TOML and in their JSON form).
//!
//! Each case changes a document a few times: a value swapped for another type, an
//! extreme, NaN, an infinity or a raw token; a key deleted or renamed; an array
//! element dropped or repeated; a deep chain of tables added; the text truncated, a
//! line repeated, random bytes inserted. The loader must then either accept the
//! document, and what it accepted simulates a short run with finite outputs (a
//! non-finite state being a typed `NonFinite` error, or in an environment a flagged
//! and counted numerical failure), or refuse it with a typed error that locates the
//! problem: it names a key of the document, or gives the line and column.
//!
//! `PROPTEST_CASES` sizes it (default 256 per property; `python benchmarks/soak.py`
//! runs more); failing cases are kept in `tests/fuzz.proptest-regressions`.

use std::collections::BTreeSet;
use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{FileFailurePersistence, TestCaseError};
use softsnake::env::batch::{Actions, Batch, StepBuffers};
use softsnake::env::presets::SCENE_PRESETS;
use softsnake::env::scene::{ActionMode, Arena, Scene, SensorNoise};
use softsnake::model::ground::FrictionPatch;
use softsnake::{rollout, Drive, Model, RolloutOptions, SnakeError, SnakeModel, Solver, SquareWaveValves};
use toml::Value;

/// Cases per property: `PROPTEST_CASES`, else 256.
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

/// One step of a path into a document.
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

/// What a value is replaced with.
#[derive(Debug, Clone)]
enum NewValue {
    Float(f64),
    Int(i64),
    Bool(bool),
    Str(&'static str),
    Array(Vec<f64>),
    EmptyTable,
    /// The number there times 10^k (another type is left as it is).
    Scaled(i32),
    Negated,
    /// Text written in place of the value as it is, valid in one format or neither.
    Raw(&'static str),
}

/// Raw tokens: NaN and infinities in both spellings, numbers beyond f64 and i64,
/// TOML's hex integers and dates, JSON's forbidden leading zeros.
const RAW: [&str; 12] = [
    "nan",
    "NaN",
    "-inf",
    "Infinity",
    "1e999",
    "-1e999",
    "1e-999",
    "18446744073709551616",
    "0x10",
    "1979-05-27",
    "007",
    "-0",
];

/// One change of a document.
#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the value at the `pick`-th path.
    Set { pick: usize, value: NewValue },
    /// Delete the key or array element at the `pick`-th path.
    Delete { pick: usize },
    /// Rename the key at the `pick`-th path (a typo).
    Rename { pick: usize },
    /// Repeat the array element at the `pick`-th path (an array one too long).
    Repeat { pick: usize },
    /// Add a chain of `depth` nested tables to the table at the `pick`-th path.
    Deep { pick: usize, depth: usize },
    /// Cut the text at byte `at` (of its length, modulo).
    Truncate { at: usize },
    /// Repeat the line at `at` (a duplicate key or table in TOML).
    RepeatLine { at: usize },
    /// Insert bytes at `at` (as text: invalid UTF-8 becomes U+FFFD).
    Insert { at: usize, bytes: Vec<u8> },
}

fn new_value() -> impl Strategy<Value = NewValue> {
    prop_oneof![
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            Just(-f64::MAX),
            Just(f64::MIN_POSITIVE),
            Just(5e-324),
            Just(0.0),
            Just(-0.0),
            Just(1e-300),
            Just(1e300),
            Just(-1.0),
            any::<f64>(),
        ]
        .prop_map(NewValue::Float),
        prop_oneof![
            Just(0i64),
            Just(-1),
            Just(1),
            Just(2),
            Just(65),
            Just(i64::MAX),
            Just(i64::MIN),
            any::<i64>()
        ]
        .prop_map(NewValue::Int),
        any::<bool>().prop_map(NewValue::Bool),
        prop_oneof![
            Just(""),
            Just("x"),
            Just("tanh"),
            Just("coulomb"),
            Just("gait"),
            Just("é\u{0}\n")
        ]
        .prop_map(NewValue::Str),
        proptest::collection::vec(-1e3..1e3f64, 0..4).prop_map(NewValue::Array),
        Just(NewValue::EmptyTable),
        prop_oneof![-40i32..40, -320i32..-100, 100i32..300].prop_map(NewValue::Scaled),
        Just(NewValue::Negated),
        proptest::sample::select(&RAW[..]).prop_map(NewValue::Raw),
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let pick = any::<usize>();
    prop_oneof![
        6 => (pick, new_value()).prop_map(|(pick, value)| Mutation::Set { pick, value }),
        2 => pick.prop_map(|pick| Mutation::Delete { pick }),
        1 => pick.prop_map(|pick| Mutation::Rename { pick }),
        1 => pick.prop_map(|pick| Mutation::Repeat { pick }),
        1 => (pick, prop_oneof![1usize..10, Just(64), Just(200)]).prop_map(|(pick, depth)| Mutation::Deep { pick, depth }),
        1 => pick.prop_map(|at| Mutation::Truncate { at }),
        1 => pick.prop_map(|at| Mutation::RepeatLine { at }),
        1 => (pick, proptest::collection::vec(any::<u8>(), 1..8)).prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
    ]
}

/// Every path into `v` (keys and array elements, depth first).
fn paths(v: &Value, prefix: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    let children: Vec<(Seg, &Value)> = match v {
        Value::Table(t) => t.iter().map(|(k, c)| (Seg::Key(k.clone()), c)).collect(),
        Value::Array(a) => a.iter().enumerate().map(|(i, c)| (Seg::Index(i), c)).collect(),
        _ => return,
    };
    for (seg, c) in children {
        prefix.push(seg);
        out.push(prefix.clone());
        paths(c, prefix, out);
        prefix.pop();
    }
}

fn get<'a>(v: &'a Value, path: &[Seg]) -> &'a Value {
    path.iter().fold(v, |v, seg| match (seg, v) {
        (Seg::Key(k), Value::Table(t)) => &t[k],
        (Seg::Index(i), Value::Array(a)) => &a[*i],
        _ => unreachable!("a path of the document"),
    })
}

fn get_mut<'a>(v: &'a mut Value, path: &[Seg]) -> &'a mut Value {
    path.iter().fold(v, |v, seg| match (seg, v) {
        (Seg::Key(k), Value::Table(t)) => t.get_mut(k).expect("a path of the document"),
        (Seg::Index(i), Value::Array(a)) => &mut a[*i],
        _ => unreachable!("a path of the document"),
    })
}

/// Every key name in `v`.
fn keys(v: &Value, out: &mut BTreeSet<String>) {
    match v {
        Value::Table(t) => {
            for (k, c) in t {
                out.insert(k.clone());
                keys(c, out);
            }
        }
        Value::Array(a) => a.iter().for_each(|c| keys(c, out)),
        _ => {}
    }
}

/// Marks a raw token in the document until the text is written.
const RAW_MARK: &str = "@@raw@@";

/// Applies the document-level mutations to `doc`; returns the raw tokens to write
/// and whether any mutation applied.
fn mutate_tree(doc: &mut Value, mutations: &[Mutation], names: &mut BTreeSet<String>) -> Vec<&'static str> {
    let mut raw = Vec::new();
    for m in mutations {
        let mut all = Vec::new();
        paths(doc, &mut Vec::new(), &mut all);
        if all.is_empty() {
            continue;
        }
        match m {
            Mutation::Set { pick, value } => {
                let target = get_mut(doc, &all[pick % all.len()]);
                *target = match (value, &*target) {
                    (NewValue::Float(x), _) => Value::Float(*x),
                    (NewValue::Int(i), _) => Value::Integer(*i),
                    (NewValue::Bool(b), _) => Value::Boolean(*b),
                    (NewValue::Str(s), _) => Value::String(s.to_string()),
                    (NewValue::Array(a), _) => Value::Array(a.iter().map(|&x| Value::Float(x)).collect()),
                    (NewValue::EmptyTable, _) => Value::Table(toml::Table::new()),
                    (NewValue::Scaled(k), Value::Float(x)) => Value::Float(x * 10f64.powi(*k)),
                    (NewValue::Scaled(k), Value::Integer(i)) => {
                        Value::Integer(i.saturating_mul(10i64.saturating_pow(k.unsigned_abs())))
                    }
                    (NewValue::Negated, Value::Float(x)) => Value::Float(-x),
                    (NewValue::Negated, Value::Integer(i)) => Value::Integer(i.wrapping_neg()),
                    (NewValue::Raw(token), _) => {
                        raw.push(*token);
                        Value::String(format!("{RAW_MARK}{}", raw.len() - 1))
                    }
                    (_, other) => other.clone(),
                };
            }
            Mutation::Delete { pick } | Mutation::Rename { pick } | Mutation::Repeat { pick } => {
                let path = &all[pick % all.len()];
                let (last, parent) = path.split_last().expect("a non-empty path");
                match (get_mut(doc, parent), last, m) {
                    (Value::Table(t), Seg::Key(k), Mutation::Rename { .. }) => {
                        let v = t.remove(k).expect("a key of the table");
                        let typo = format!("{k}_x");
                        names.insert(typo.clone());
                        t.insert(typo, v);
                    }
                    (Value::Table(t), Seg::Key(k), Mutation::Delete { .. }) => {
                        t.remove(k);
                    }
                    (Value::Array(a), Seg::Index(i), Mutation::Delete { .. }) => {
                        a.remove(*i);
                    }
                    (Value::Array(a), Seg::Index(i), _) => {
                        let v = a[*i].clone();
                        a.insert(*i, v);
                    }
                    _ => {}
                }
            }
            Mutation::Deep { pick, depth } => {
                let mut chain = Value::Integer(1);
                for _ in 0..*depth {
                    let mut t = toml::Table::new();
                    t.insert("deep".into(), chain);
                    chain = Value::Table(t);
                }
                names.insert("deep".into());
                let tables: Vec<&Vec<Seg>> = all.iter().filter(|p| matches!(get(doc, p), Value::Table(_))).collect();
                let target = match tables.len() {
                    0 => &mut *doc,
                    n => {
                        let p = tables[pick % n].clone();
                        get_mut(doc, &p)
                    }
                };
                if let Value::Table(t) = target {
                    t.insert("deep".into(), chain);
                }
            }
            Mutation::Truncate { .. } | Mutation::RepeatLine { .. } | Mutation::Insert { .. } => {}
        }
    }
    raw
}

/// Applies the text-level mutations.
fn mutate_text(mut text: String, mutations: &[Mutation]) -> String {
    for m in mutations {
        match m {
            Mutation::Truncate { at } => {
                let mut cut = at % (text.len() + 1);
                while !text.is_char_boundary(cut) {
                    cut -= 1;
                }
                text.truncate(cut);
            }
            Mutation::RepeatLine { at } => {
                let lines: Vec<&str> = text.lines().collect();
                if !lines.is_empty() {
                    let i = at % lines.len();
                    let mut out: Vec<&str> = lines[..=i].to_vec();
                    out.extend_from_slice(&lines[i..]);
                    text = out.join("\n");
                }
            }
            Mutation::Insert { at, bytes } => {
                let mut cut = at % (text.len() + 1);
                while !text.is_char_boundary(cut) {
                    cut -= 1;
                }
                text.insert_str(cut, &String::from_utf8_lossy(bytes));
            }
            _ => {}
        }
    }
    text
}

/// The format of a document.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Toml,
    Json,
}

/// Mutates `original` (a document in `format`); returns the text and the names that
/// an error may use to locate the problem.
fn mutated(original: &str, format: Format, mutations: &[Mutation]) -> Option<(String, BTreeSet<String>)> {
    let mut doc: Value = match format {
        Format::Toml => Value::Table(original.parse().expect("a preset parses")),
        Format::Json => serde_json::from_str(original).expect("a preset parses"),
    };
    let mut names = BTreeSet::new();
    keys(&doc, &mut names);
    let raw = mutate_tree(&mut doc, mutations, &mut names);
    keys(&doc, &mut names);
    // a document TOML cannot write (a table after values in an array) is skipped
    let mut text = match format {
        Format::Toml => toml::to_string(&doc).ok()?,
        Format::Json => serde_json::to_string_pretty(&doc).ok()?,
    };
    for (i, token) in raw.iter().enumerate() {
        text = text.replace(&format!("\"{RAW_MARK}{i}\""), token);
    }
    Some((mutate_text(text, mutations), names))
}

/// A refusal is typed and locates the problem: it names a key of the document (or
/// one the mutations wrote), or gives the line and column.
fn located(e: &SnakeError, names: &BTreeSet<String>, text: &str) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    let names_key = names.iter().any(|n| msg.contains(n.as_str()));
    let line = msg.contains("line") && msg.contains("column");
    prop_assert!(
        names_key || line,
        "an error that names no key and no line: {}\n--- document ---\n{}",
        msg,
        text
    );
    Ok(())
}

/// A short implicit rollout of an accepted model under the default valve gait: its
/// records are finite, or it fails with a typed error.
fn simulate_model(m: &SnakeModel) -> Result<(), TestCaseError> {
    let model = Model::new(m.clone()).map_err(|e| TestCaseError::fail(format!("an accepted model is refused: {e}")))?;
    let opts = RolloutOptions {
        duration: 0.2,
        dt: 0.01,
        solver: Solver::Implicit,
        record_dt: 0.05,
    };
    let gait = SquareWaveValves::new(0.5, m.actuator.p_max.min(3.75));
    match rollout(&model, Drive::SquareWave(gait), &opts) {
        Ok(tr) => {
            prop_assert_eq!(tr.t.len(), 5);
            let scalars = [tr.t.as_slice(), &tr.heading, &tr.heading_rate, &tr.theta, &tr.kappa];
            let energies = [tr.kinetic_energy.as_slice(), &tr.angular_momentum];
            prop_assert!(
                scalars.iter().chain(&energies).all(|s| s.iter().all(|x| x.is_finite())),
                "a non-finite record"
            );
            let vecs = [&tr.com, &tr.com_vel, &tr.links];
            prop_assert!(
                vecs.iter()
                    .all(|s| s.iter().all(|x| x[0].is_finite() && x[1].is_finite())),
                "a non-finite record"
            );
        }
        Err(SnakeError::NonFinite { .. } | SnakeError::StepUnderflow { .. }) => {}
        Err(e @ (SnakeError::InvalidParameter { .. } | SnakeError::Unsupported(_))) => {
            prop_assert!(!e.to_string().is_empty());
        }
        Err(e) => return Err(TestCaseError::fail(format!("unexpected error kind: {e:?}"))),
    }
    Ok(())
}

/// An accepted scene builds a batch of two environments (or refuses by name) and
/// steps it: every observation, reward and reward term finite, every numerical
/// failure flagged and counted. Scenes of many physics steps per control step run
/// fewer steps (the run stays short).
fn simulate_scene(scene: Scene) -> Result<(), TestCaseError> {
    let n = 2;
    let substeps = scene.substeps();
    let gait = scene.action_mode == ActionMode::Gait;
    let mut b = match Batch::new(scene, n, 7, Some(1)) {
        Ok(b) => b,
        Err(e @ (SnakeError::InvalidParameter { .. } | SnakeError::Unsupported(_))) => {
            prop_assert!(!e.to_string().is_empty());
            return Ok(());
        }
        Err(e) => return Err(TestCaseError::fail(format!("unexpected error kind: {e:?}"))),
    };
    let mut buf = StepBuffers::new(&b);
    b.reset(Some(7), &mut buf.obs)
        .map_err(|e| TestCaseError::fail(format!("reset failed: {e}")))?;
    prop_assert!(buf.obs.iter().all(|v| v.is_finite()), "a non-finite first observation");
    let steps = match substeps {
        0..=50 => 4,
        51..=5000 => 1,
        _ => 0,
    };
    let a = n * b.action_dim();
    let mut flagged = 0;
    for k in 0..steps {
        let valves: Vec<u8> = (0..a).map(|i| u8::from((i + k) % 3 == 0)).collect();
        let values: Vec<f32> = (0..a).map(|i| ((i + k) as f32).sin()).collect();
        let actions = if gait {
            Actions::Gait(&values)
        } else {
            Actions::Valves(&valves)
        };
        b.step(actions, buf.outputs())
            .map_err(|e| TestCaseError::fail(format!("step failed: {e}")))?;
        prop_assert!(buf.obs.iter().all(|v| v.is_finite()), "a non-finite observation");
        prop_assert!(buf.reward.iter().all(|v| v.is_finite()), "a non-finite reward");
        prop_assert!(buf.terms.iter().all(|v| v.is_finite()), "a non-finite reward term");
        flagged += buf.failure.iter().filter(|&&f| f != 0).count() as u64;
    }
    prop_assert_eq!(b.failures(), flagged, "every numerical failure is counted");
    Ok(())
}

/// The model presets' TOML files, by name.
fn model_presets() -> Vec<(String, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("envs/models");
    let mut out: Vec<(String, String)> = std::fs::read_dir(&dir)
        .expect("envs/models")
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.display().to_string(),
                std::fs::read_to_string(&p).expect("a readable preset"),
            )
        })
        .collect();
    out.sort();
    assert!(out.len() >= 2, "the model presets are found");
    out
}

/// Every scene to mutate: each registered scene as written, expanded to every key,
/// and with its model inlined and every optional table present.
fn scene_documents() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for p in SCENE_PRESETS {
        let scene = Scene::from_toml(p.toml).expect("a preset scene");
        let mut full = scene.clone();
        full.model = Some(scene.base_model().expect("a preset model"));
        full.preset = None;
        full.observations = Some(vec!["kappa".into(), "velocity".into(), "clock".into()]);
        full.sensor_noise = Some(SensorNoise {
            kappa: 0.5,
            kappa_dot: 0.1,
            velocity: 0.01,
            heading_rate: 0.01,
            heading: 0.01,
            position: 0.01,
        });
        full.arena = Some(Arena { radius: 2.0 });
        full.friction_patches = vec![FrictionPatch {
            min: [0.3, -1.0],
            max: [0.6, 1.0],
            mu_scale: 0.5,
        }];
        Scene::from_toml(&full.to_toml()).expect("the full scene is valid");
        out.push((format!("{} (as written)", p.name), p.toml.to_string()));
        out.push((format!("{} (every key)", p.name), scene.to_toml()));
        out.push((format!("{} (model inlined, every table)", p.name), full.to_toml()));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(),
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_scenes_load_and_run_finitely_or_are_refused_by_name(
        which in any::<usize>(),
        mutations in proptest::collection::vec(mutation(), 1..4),
    ) {
        let docs = scene_documents();
        let (_name, original) = &docs[which % docs.len()];
        let Some((text, names)) = mutated(original, Format::Toml, &mutations) else { return Ok(()) };
        match Scene::from_toml(&text) {
            Ok(scene) => simulate_scene(scene)?,
            Err(e) => located(&e, &names, &text)?,
        }
    }

    #[test]
    fn mutated_models_load_and_run_finitely_or_are_refused_by_name(
        which in any::<usize>(),
        json in any::<bool>(),
        mutations in proptest::collection::vec(mutation(), 1..4),
    ) {
        let presets = model_presets();
        let (_name, original) = &presets[which % presets.len()];
        let (format, original) = if json {
            (Format::Json, SnakeModel::from_toml(original).expect("a preset model").to_json())
        } else {
            (Format::Toml, original.clone())
        };
        let Some((text, names)) = mutated(&original, format, &mutations) else { return Ok(()) };
        let loaded = match format {
            Format::Toml => SnakeModel::from_toml(&text),
            Format::Json => SnakeModel::from_json(&text),
        };
        match loaded {
            Ok(m) => simulate_model(&m)?,
            Err(e) => located(&e, &names, &text)?,
        }
    }
}

/// Documents nested far deeper than any scene or model: a typed error, not a
/// stack overflow.
#[test]
fn deeply_nested_documents_are_refused_without_a_crash() {
    for depth in [10, 200, 5_000, 100_000] {
        let header = format!("[{}]\nx = 1\n", vec!["a"; depth].join("."));
        let arrays = format!("x = {}1{}\n", "[".repeat(depth), "]".repeat(depth));
        let tables = format!("x = {}1{}\n", "{a = ".repeat(depth), "}".repeat(depth));
        for text in [&header, &arrays, &tables] {
            let e = Scene::from_toml(text).unwrap_err();
            assert!(matches!(e, SnakeError::Parse { .. }), "{depth}: {e}");
            let e = SnakeModel::from_toml(text).unwrap_err();
            assert!(matches!(e, SnakeError::Parse { .. }), "{depth}: {e}");
        }
        let json = format!("{}1{}", "[".repeat(depth), "]".repeat(depth));
        let e = SnakeModel::from_json(&json).unwrap_err();
        assert!(matches!(e, SnakeError::Parse { .. }), "{depth}: {e}");
    }
}

/// Every float of every document (a scene with its model inlined and every table,
/// a model preset as TOML and as JSON) scaled by powers of ten from 1e-300 to 1e300,
/// one at a time: the sweep that reaches the overflows a random case seldom hits (a
/// near-zero time constant, a huge friction factor).
#[test]
fn every_float_of_every_preset_scaled_by_powers_of_ten_runs_finitely_or_is_refused() {
    const POWERS: [i32; 10] = [-300, -160, -40, -12, -3, 3, 12, 40, 160, 300];
    let mut docs: Vec<(Format, String)> = scene_documents()
        .into_iter()
        .filter(|(name, _)| name.contains("inlined"))
        .map(|(_, text)| (Format::Toml, text))
        .collect();
    for (_, text) in model_presets() {
        docs.push((Format::Json, SnakeModel::from_toml(&text).unwrap().to_json()));
        docs.push((Format::Toml, text));
    }
    let mut runs = 0;
    for (format, original) in &docs {
        let doc: Value = match format {
            Format::Toml => Value::Table(original.parse().unwrap()),
            Format::Json => serde_json::from_str(original).unwrap(),
        };
        let mut all = Vec::new();
        paths(&doc, &mut Vec::new(), &mut all);
        let scene = original.contains("control_period");
        for (pick, path) in all.iter().enumerate() {
            if !matches!(get(&doc, path), Value::Float(_)) {
                continue;
            }
            for k in POWERS {
                let mutation = [Mutation::Set {
                    pick,
                    value: NewValue::Scaled(k),
                }];
                let (text, names) = mutated(original, *format, &mutation).expect("a writable document");
                let result = if scene {
                    match Scene::from_toml(&text) {
                        Ok(s) => simulate_scene(s),
                        Err(e) => located(&e, &names, &text),
                    }
                } else {
                    let loaded = match format {
                        Format::Toml => SnakeModel::from_toml(&text),
                        Format::Json => SnakeModel::from_json(&text),
                    };
                    match loaded {
                        Ok(m) => simulate_model(&m),
                        Err(e) => located(&e, &names, &text),
                    }
                };
                if let Err(e) = result {
                    panic!("{path:?} times 1e{k}: {e}");
                }
                runs += 1;
            }
        }
    }
    assert!(runs > 500, "{runs} documents");
}
