//! The bundled heading models reproduce their model cards: the held-out
//! synthetic test set is rendered again from its seeds (`hde-train
//! gen-synthetic --out runs/data/test --seed 9000 --sequences 40 --frames 12
//! --step 7`; PNG is lossless, so the crops are the ones `eval` reads from
//! disk) and scored through ONNX Runtime, the daemon's own path. A
//! retrained model that forgets to update its card
//! (`models/heading-mobilenet-a025.md` for the default,
//! `models/heading-mobilenet-a025-synthetic.md` for the synthetic-only model
//! it was fine-tuned from, `models/heading-mobilenet-a025-vtest.md` for the
//! vtest fine-tune) fails here, and so does a generator change that
//! moves the test set under the cards. The figures are read from each
//! card's table, so the card is the one place they are written.

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use hde_train::data::{Dataset, SyntheticSpec};

/// One row of a card's table: crops, within 22.5°, within 45°, MSE.
type Row = (usize, usize, usize, f64);

/// Each bundled model's file in `models/` with its card beside it.
const MODELS: [&str; 3] = [
    hde_model::paths::DEFAULT_MODEL,
    "heading-mobilenet-a025-synthetic.onnx",
    "heading-mobilenet-a025-vtest.onnx",
];

/// The rows all, person, car of the card's held-out table: `| class | n |
/// MSE | … | share (count) | share (count) |`, the counts within 22.5° and
/// within 45° the last two cells that end in an integer in parentheses.
fn card_rows(card: &str) -> [Row; 3] {
    ["all", "person", "car"].map(|class| {
        let line = card
            .lines()
            .find(|l| l.starts_with(&format!("| {class} |")))
            .unwrap_or_else(|| panic!("no `| {class} |` row"));
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let counts: Vec<usize> = cells
            .iter()
            .filter_map(|c| c.strip_suffix(')')?.rsplit_once('(')?.1.parse().ok())
            .collect();
        let [.., within_22, within_45] = counts[..] else {
            panic!("{line}: two counts in parentheses expected");
        };
        let n = cells[2].parse().expect("crops");
        (n, within_22, within_45, cells[3].parse().expect("MSE"))
    })
}

#[test]
fn the_bundled_models_score_what_their_cards_say_on_the_held_out_set() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let lib = root
        .join(".deps/onnxruntime")
        .join(hde_model::paths::ORT_LIBRARY);
    let lib = hde_model::paths::ort_library(Some(&lib), "")
        .expect("ONNX Runtime library: run `make setup`");
    let spec = SyntheticSpec {
        seed: 9000,
        sequences: 40,
        frames: 12,
        step: 7,
        ..SyntheticSpec::default()
    };
    let data = Dataset::synthetic(&spec, |_| {}).expect("render the test set");
    for file in MODELS {
        let model = root.join("models").join(file);
        let card = model.with_extension("md");
        let card = card_rows(&std::fs::read_to_string(&card).expect("the card"));
        let preds = hde_train::eval::predict_onnx(&lib, &model, &data).expect("inference");
        let m = hde_train::eval::metrics(&data, &preds);
        for ((name, c), (n, within_22, within_45, mse)) in m.rows().into_iter().zip(card) {
            let count = |share: f64| (share * c.n as f64).round() as usize;
            assert_eq!(
                (c.n, count(c.acc_22_5), count(c.acc_45)),
                (n, within_22, within_45),
                "{file} {name}: crops, within 22.5°, within 45° \
                 (card: {n}, {within_22}, {within_45}): {c:?}"
            );
            assert!(
                // The cards give four decimals.
                (c.mse - mse).abs() <= 5e-5,
                "{file} {name}: MSE {:.4}, card {mse}",
                c.mse
            );
        }
    }
}
