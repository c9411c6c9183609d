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
//! moves the test set under the cards.

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use hde_train::data::{Dataset, SyntheticSpec};

/// One row of the card's table: crops, within 22.5°, within 45°, MSE.
type Row = (usize, usize, usize, f64);

/// Each model's file in `models/` and its card's table, rows all, person,
/// car.
const CARDS: [(&str, [Row; 3]); 3] = [
    (
        hde_model::paths::DEFAULT_MODEL,
        [
            (480, 410, 445, 0.0964),
            (240, 179, 210, 0.1399),
            (240, 231, 235, 0.0529),
        ],
    ),
    (
        "heading-mobilenet-a025-synthetic.onnx",
        [
            (480, 434, 462, 0.0652),
            (240, 198, 225, 0.0942),
            (240, 236, 237, 0.0362),
        ],
    ),
    (
        "heading-mobilenet-a025-vtest.onnx",
        [
            (480, 402, 441, 0.0916),
            (240, 170, 206, 0.1493),
            (240, 232, 235, 0.0339),
        ],
    ),
];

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
    for (file, card) in CARDS {
        let model = root.join("models").join(file);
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
