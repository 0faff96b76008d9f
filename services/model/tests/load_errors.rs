//! Loading refuses bad models with an error that names the culprit.

use std::path::PathBuf;

use vigil_model::weights::{Tensor, Weights};
use vigil_model::{LoadError, Model};

/// A fresh directory per call: tests run in parallel and reuse tags.
fn dir(tag: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("vigil_load_{tag}_{}_{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn load_err(w: &Weights, tag: &str) -> String {
    let d = dir(tag);
    w.save(&d).unwrap();
    let e = Model::load(&d).unwrap_err();
    std::fs::remove_dir_all(&d).unwrap();
    e.to_string()
}

#[test]
fn good_model_loads() {
    let d = dir("good");
    Weights::random(4).save(&d).unwrap();
    let m = Model::load(&d).unwrap();
    assert_eq!(m.config.hidden, 64);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn wrong_shape_names_the_tensor() {
    let mut w = Weights::random(4);
    let t = w.tensors.get_mut("dec.sv_head.2.weight").unwrap();
    *t = Tensor {
        shape: vec![19, 64],
        data: vec![0.0; 19 * 64],
    };
    // model.json's table agrees with the file, so the safetensors check is what fires.
    w.config
        .tensors
        .insert("dec.sv_head.2.weight".into(), vec![19, 64]);
    let e = load_err(&w, "shape");
    assert!(
        e.contains("`dec.sv_head.2.weight`") && e.contains("[19, 64]") && e.contains("[20, 64]"),
        "{e}"
    );
}

#[test]
fn missing_tensor_is_named() {
    let mut w = Weights::random(4);
    w.tensors.remove("bb.la.norm2.bias");
    let e = load_err(&w, "missing");
    assert!(
        e.contains("`bb.la.norm2.bias`") && e.contains("missing"),
        "{e}"
    );
    // Also when model.json still lists it.
    let mut w = Weights::random(4);
    w.tensors.remove("bb.pos_emb");
    w.config.tensors.remove("bb.pos_emb");
    let e = load_err(&w, "missing2");
    assert!(e.contains("`bb.pos_emb`") && e.contains("missing"), "{e}");
}

#[test]
fn extra_tensor_is_named() {
    let mut w = Weights::random(4);
    w.tensors.insert(
        "dec.extra.weight".into(),
        Tensor {
            shape: vec![2],
            data: vec![0.0; 2],
        },
    );
    let e = load_err(&w, "extra");
    assert!(e.contains("`dec.extra.weight`"), "{e}");
}

#[test]
fn dimension_disagreeing_with_caps_names_the_key() {
    for (key, set) in [
        (
            "hidden",
            (|c: &mut vigil_model::weights::ModelConfig| c.hidden = 128) as fn(&mut _),
        ),
        ("modes", |c| c.modes = 8),
        ("agents", |c| c.agents = 17),
        ("k_aa", |c| c.k_aa = 6),
        ("horizon", |c| c.horizon = 60),
    ] {
        let mut w = Weights::random(4);
        set(&mut w.config);
        let e = load_err(&w, key);
        assert!(
            e.contains(&format!("`{key}`")) && e.contains("caps"),
            "{key}: {e}"
        );
    }
    let mut w = Weights::random(4);
    w.config.version = 4;
    assert!(load_err(&w, "version").contains("version 4"));
}

#[test]
fn v2_settings_are_checked() {
    use vigil_model::weights::{Decode, ModelConfig};
    // The v2 settings load and round-trip through model.json.
    let mut w = Weights::random(4);
    w.config = ModelConfig {
        train: w.config.train.clone(),
        ..ModelConfig::v2()
    };
    let dir = std::env::temp_dir().join(format!("vigil_v2cfg_{}", std::process::id()));
    w.save(&dir).unwrap();
    let text = std::fs::read_to_string(dir.join("model.json")).unwrap();
    assert!(
        text.contains("\"sv_chunks\": 6") && text.contains("\"ego_neighbours\""),
        "{text}"
    );
    let m = Model::load(&dir).unwrap();
    assert_eq!(
        (m.config.sv_chunks, m.config.decode),
        (6, Decode::EgoNeighbours)
    );
    std::fs::remove_dir_all(&dir).unwrap();
    // decode_neighbours: written only when it caps the list, read back.
    assert!(!text.contains("decode_neighbours"), "{text}");
    let mut w4 = w.clone();
    w4.config.decode_neighbours = 4;
    let text = serde_json::to_string(&w4.config).unwrap();
    assert!(text.contains("\"decode_neighbours\":4"), "{text}");
    let back: ModelConfig = serde_json::from_str(&text).unwrap();
    assert_eq!(back.decode_neighbours, 4);
    // A v1 file has neither key.
    let w1 = Weights::random(4);
    let text = serde_json::to_string(&w1.config).unwrap();
    assert!(
        !text.contains("sv_chunks") && !text.contains("decode"),
        "{text}"
    );
    // Out of range, or v2 settings under version 1.
    for (set, want) in [
        (
            (|c: &mut ModelConfig| c.sv_chunks = 0) as fn(&mut _),
            "sv_chunks",
        ),
        (|c| c.sv_chunks = 17, "sv_chunks"),
        (
            |c| {
                c.version = 1;
                c.decode = Decode::EgoNeighbours
            },
            "version",
        ),
        (|c| c.decode_neighbours = 0, "decode_neighbours"),
        (|c| c.decode_neighbours = 9, "decode_neighbours"),
        (
            |c| {
                c.decode = Decode::All;
                c.decode_neighbours = 4
            },
            "decode_neighbours",
        ),
    ] {
        let mut w = w.clone();
        set(&mut w.config);
        let e = load_err(&w, want);
        assert!(e.contains(want), "{e}");
    }
    // An unknown decode mode is a JSON error naming the file.
    let dir = std::env::temp_dir().join(format!("vigil_v2bad_{}", std::process::id()));
    w.save(&dir).unwrap();
    let p = dir.join("model.json");
    let t = std::fs::read_to_string(&p)
        .unwrap()
        .replace("ego_neighbours", "nearest");
    std::fs::write(&p, t).unwrap();
    let e = Model::load(&dir).unwrap_err().to_string();
    assert!(e.contains("model.json") && e.contains("nearest"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn v3_settings_and_feature_rules_are_checked() {
    use vigil_model::features::Rules;
    use vigil_model::weights::{Decode, ModelConfig};
    // The v3 settings load and round-trip through model.json, rules included.
    let mut w = Weights::random(4);
    w.config = ModelConfig {
        train: w.config.train.clone(),
        ..ModelConfig::v3()
    };
    let dir = std::env::temp_dir().join(format!("vigil_v3cfg_{}", std::process::id()));
    w.save(&dir).unwrap();
    let text = std::fs::read_to_string(dir.join("model.json")).unwrap();
    assert!(
        text.contains("\"monitor_chunks\": 6") && text.contains("\"features\": \"v2\""),
        "{text}"
    );
    assert!(!text.contains("sv_chunks"), "16 is the default: {text}");
    let m = Model::load(&dir).unwrap();
    assert_eq!(
        (m.config.version, m.config.sv_chunks, m.config.decode),
        (3, vigil_interfaces::CHUNKS, Decode::EgoNeighbours)
    );
    assert_eq!((m.monitor_chunks(), m.features()), (Some(6), Rules::V2));
    // Unknown feature rules are a JSON error naming the file.
    let p = dir.join("model.json");
    std::fs::write(&p, text.replace("\"v2\"", "\"v9\"")).unwrap();
    let e = Model::load(&dir).unwrap_err().to_string();
    assert!(e.contains("model.json") && e.contains("v9"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    // Absent keys: v1 rules and no monitor horizon (every file written before v3).
    let w1 = Weights::random(4);
    let text = serde_json::to_string(&w1.config).unwrap();
    assert!(
        !text.contains("features") && !text.contains("monitor_chunks"),
        "{text}"
    );
    let m1 = Model::from_weights(&w1).unwrap();
    assert_eq!((m1.monitor_chunks(), m1.features()), (None, Rules::V1));
    // monitor_chunks only in version 3, and within 1..=16 there.
    for (set, want) in [
        (
            (|c: &mut ModelConfig| c.monitor_chunks = 0) as fn(&mut _),
            "monitor_chunks",
        ),
        (|c| c.monitor_chunks = 17, "monitor_chunks"),
        (|c| c.version = 2, "version"),
    ] {
        let mut w = w.clone();
        set(&mut w.config);
        let e = load_err(&w, want);
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn from_weights_checks_too() {
    let mut w = Weights::random(4);
    w.tensors
        .get_mut("dec.int.attn.k.weight")
        .unwrap()
        .data
        .pop();
    let e = Model::from_weights(&w).unwrap_err();
    assert!(
        matches!(&e, LoadError::Shape { name, .. } if name == "dec.int.attn.k.weight"),
        "{e}"
    );
}
