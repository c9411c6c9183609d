//! `hde-train`: the learning side of the paper (Wang et al., ICRA 2019).
//!
//! * [`data`]: crops with optional labels grouped in temporally continuous
//!   sequences, generated from the synthetic scenes or read from the
//!   documented on-disk format (so a user's own footage comes in the same way);
//! * [`augment`]: the mirror, gain, contrast, grey and blur at batch time;
//! * [`net`]: the MobileNetV1-style regressor to `(cos θ, sin θ)`;
//! * [`landmarks`]: the pose teacher's body landmarks, an auxiliary target;
//! * [`loss`]: MSE on labels and the continuity losses of Eq. 2 and Eq. 6;
//! * [`sampler`]: how the labeled crops and unlabeled windows are drawn;
//! * [`train`]: one labeled batch and one unlabeled sequence per iteration,
//!   loss = L_l + λ·L_u, checkpoints and resume;
//! * [`eval`]: MSE, AngleDiff, accuracy at π/8 and π/4, through burn or
//!   through ONNX Runtime on the exported model;
//! * [`export`]: ONNX honouring the daemon's model contract, and [`import`]
//!   its weights back for fine-tuning a shipped model;
//! * [`widen`]: a trained network's weights copied into a wider one
//!   (Net2WiderNet), the same function to start a wider training from;
//! * [`label`]: labels for recorded tracks, from motion, a pose teacher and
//!   by hand;
//! * [`split`]: a labelled recording split by track into training and
//!   validation index files;
//! * [`table2`]: the paper's Table II on real video (no fine-tune, SL and
//!   SSL fine-tunes, with every label and a few per video);
//! * [`experiment`]: the label-efficiency experiment of the paper's Figure 4;
//! * [`cli`]: flags shared by `hde-train` and the example programs.
//!
//! burn stays out of the daemon: this crate depends on the light libraries
//! (`hde-vision` for the crop kernel and geometry, `hde-model` for ONNX
//! Runtime, `hde-config` for a recording's camera), never the other way.

pub mod augment;
pub mod cli;
pub mod data;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod import;
pub mod label;
pub mod landmarks;
pub mod loss;
pub mod net;
pub mod sampler;
pub mod split;
pub mod table2;
pub mod train;
pub mod widen;
