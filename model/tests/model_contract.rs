//! The model contract is checked at load with an error naming the mismatch,
//! and the borrowed-tensor inference path computes what numpy computes.
//!
//! Needs the ONNX Runtime library that `make setup` fetches.

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use hde_model::heading::{ContractMismatch, HeadingModel, ModelError};
use hde_shm_types::CROP_TENSOR_LEN;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn ort() -> PathBuf {
    let p = repo()
        .join(".deps/onnxruntime")
        .join(hde_model::paths::ORT_LIBRARY);
    hde_model::paths::ort_library(Some(&p), "").expect("ONNX Runtime library: run `make setup`")
}

fn load(name: &str) -> Result<HeadingModel, ModelError> {
    HeadingModel::load(&ort(), &fixture(name), 1)
}

fn mismatch(name: &str) -> (ContractMismatch, String) {
    match load(name) {
        Err(e @ ModelError::Contract { .. }) => {
            let text = e.to_string();
            let ModelError::Contract { mismatch, .. } = e else {
                unreachable!()
            };
            (mismatch, text)
        }
        Err(e) => panic!("{name}: expected a contract error, got {e}"),
        Ok(_) => panic!("{name}: accepted"),
    }
}

#[test]
fn wrong_names_are_named() {
    let (m, text) = mismatch("wrong_input_name.onnx");
    assert_eq!(
        m,
        ContractMismatch::Name {
            role: "input",
            found: "images".into(),
            expected: "crop"
        }
    );
    assert!(
        text.contains("wrong_input_name.onnx")
            && text.contains("`images`")
            && text.contains("`crop`"),
        "{text}"
    );
    let (m, _) = mismatch("wrong_output_name.onnx");
    assert_eq!(
        m,
        ContractMismatch::Name {
            role: "output",
            found: "angles".into(),
            expected: "heading"
        }
    );
}

#[test]
fn wrong_shapes_are_named_with_the_expected_shape() {
    let (m, text) = mismatch("wrong_input_shape.onnx");
    assert!(
        matches!(&m, ContractMismatch::Shape { name, found, .. } if name == "crop" && found == &vec![-1, 3, 128, 128]),
        "{m:?}"
    );
    assert!(text.contains("[N, 3, 192, 192]"), "{text}");
    let (m, _) = mismatch("wrong_output_shape.onnx");
    assert!(
        matches!(&m, ContractMismatch::Shape { name, found, .. } if name == "heading" && found == &vec![-1, 3]),
        "{m:?}"
    );
}

#[test]
fn wrong_element_types_are_named() {
    let (m, _) = mismatch("wrong_input_type.onnx");
    assert!(
        matches!(&m, ContractMismatch::ElementType { name, found } if name == "crop" && found.contains("Float64")),
        "{m:?}"
    );
    let (m, _) = mismatch("wrong_output_type.onnx");
    assert!(
        matches!(&m, ContractMismatch::ElementType { name, found } if name == "heading" && found.contains("Int64")),
        "{m:?}"
    );
}

#[test]
fn extra_inputs_are_refused() {
    let (m, _) = mismatch("two_inputs.onnx");
    assert_eq!(
        m,
        ContractMismatch::Arity {
            inputs: 2,
            outputs: 1
        }
    );
}

#[test]
fn unreadable_models_are_load_errors_not_panics() {
    for name in ["not_onnx.onnx", "truncated.onnx"] {
        match load(name) {
            Err(ModelError::Load { path, reason }) => {
                assert!(path.ends_with(name) && !reason.is_empty());
            }
            Err(e) => panic!("{name}: unexpected error {e}"),
            Ok(_) => panic!("{name}: accepted"),
        }
    }
    assert!(matches!(load("missing.onnx"), Err(ModelError::Read { .. })));
}

#[test]
fn the_stand_in_model_computes_what_numpy_computes() {
    // expected.json holds numpy's outputs of the stand-in (models/standin/).
    let path = repo().join("models/heading-standin.onnx");
    let mut model =
        HeadingModel::load(&ort(), &path, 1).expect("stand-in model honours the contract");
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    for (c, want) in expected.as_object().unwrap() {
        let v: f32 = c.parse().unwrap();
        let out = model.run(&vec![v; CROP_TENSOR_LEN]).unwrap();
        for k in 0..2 {
            let w = want[k].as_f64().unwrap() as f32;
            assert!(
                (out[k] - w).abs() < 1e-4,
                "input {v}: output {out:?}, numpy {want}"
            );
        }
    }
    assert!(
        model.run(&[0.0; 10]).is_err(),
        "a short tensor must be refused"
    );
}

#[test]
fn the_default_model_honours_the_contract_and_answers() {
    let path = repo().join("models").join(hde_model::paths::DEFAULT_MODEL);
    let mut model =
        HeadingModel::load(&ort(), &path, 1).expect("default model honours the contract");
    let out = model.run(&vec![0.1; CROP_TENSOR_LEN]).unwrap();
    assert!(out.iter().all(|v| v.is_finite()));
}
