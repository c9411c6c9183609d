//! hde's models through ONNX Runtime (`ort`, the runtime loaded at run time
//! from a path): the heading model with its contract checked at load, the
//! person / vehicle detector's session, and where the runtime library and
//! the models are found on a checkout or an installed system.
//!
//! * [`heading`]: one input `crop` `[N, 3, 192, 192]`, one output `heading`
//!   `[N, 2]` = `(cos θ_image, sin θ_image)` (`docs/architecture.md`, "The
//!   model contract"); [`heading::HeadingModel`] runs it.
//! * [`detector`]: SSD-MobileNetV2 (Open Images v4), decoded by
//!   `hde_vision::detection`.
//! * [`paths`]: flag, environment, config key, beside the executable, the
//!   repository: the first that exists wins.

pub mod detector;
pub mod heading;
pub mod paths;
