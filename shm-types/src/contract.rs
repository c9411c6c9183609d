//! The wire contract as data, for programs in other languages and for
//! `hde contract --json`: every payload's size, alignment and field
//! offsets, and every service's name, types and queue sizes
//! (`docs/consumers.md`).
//!
//! Nothing here is typed by hand: sizes and offsets come from
//! `core::mem::{size_of, align_of, offset_of}` of the Rust types, type
//! names from their iceoryx2 `ZeroCopySend` implementation, queue sizes
//! from the [`ServiceSpec`]s the daemon opens its services with. The
//! `layout!` macro refuses to compile when a field is missing from its list
//! or listed with another type.
//!
//! ```
//! use hde_shm_types::contract;
//!
//! let pose = contract::types().into_iter().find(|t| t.name == "ActorPose").unwrap();
//! assert_eq!(pose.type_name, "hde::ActorPose@1");
//! assert_eq!(pose.field("x").unwrap().offset, 64);
//! ```

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::open::{self, ServiceSpec, LAYOUT_ATTRIBUTE};
use crate::*;

/// One field of a `#[repr(C)]` payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// The field's name in Rust (and in the C header).
    pub name: &'static str,
    /// Its Rust type, e.g. `f64`, `[f64; 9]`, `FrameMeta`.
    pub ty: &'static str,
    /// Bytes from the start of the struct.
    pub offset: usize,
    /// Bytes it occupies.
    pub size: usize,
}

/// Layout of one payload type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust type's name.
    pub name: &'static str,
    /// The iceoryx2 type name, checked by iceoryx2 when a service is opened.
    pub type_name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// The fields in declaration (and memory) order.
    pub fields: Vec<Field>,
}

impl TypeLayout {
    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// The iceoryx2 type name of `T`.
fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: calling `type_name` only reads the name; the promise its
    // `unsafe` asks for (the same layout in every language) is made by the
    // payloads' `#[repr(C)]` declarations and checked by this contract.
    unsafe { <T as ZeroCopySend>::type_name() }
}

macro_rules! layout {
    ($t:ident { $($f:ident : $ft:ty),* $(,)? }) => {{
        // Compile-time checks: every field is listed (the pattern has no
        // `..`), with its real type.
        let _complete = |v: &$t| {
            let $t { $($f: _),* } = v;
        };
        $(let _typed: fn(&$t) -> &$ft = |v| &v.$f;)*
        TypeLayout {
            name: stringify!($t),
            type_name: type_name_of::<$t>(),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f),
                ty: stringify!($ft),
                offset: offset_of!($t, $f),
                size: size_of::<$ft>(),
            }),*],
        }
    }};
}

/// Every payload and user-header type of the services.
pub fn types() -> Vec<TypeLayout> {
    vec![
        layout!(FrameMeta {
            seq: u64,
            capture_ns: u64,
            source_id: u32,
            _reserved: u32,
            done_ns: [u64; 5]
        }),
        layout!(FrameHeader {
            meta: FrameMeta,
            width: u32,
            height: u32,
            stride: u32,
            format: u32
        }),
        layout!(PixelBox {
            x0: f32,
            y0: f32,
            x1: f32,
            y1: f32
        }),
        layout!(Detection {
            rect: PixelBox,
            class: u32,
            score: f32,
            track_id: u64
        }),
        layout!(Detections {
            meta: FrameMeta,
            count: u32,
            actor_index: i32,
            actor_track_id: u64,
            boxes: [Detection; 32],
        }),
        layout!(Intrinsics {
            fx: f64,
            fy: f64,
            cx: f64,
            cy: f64,
            distortion: [f64; 5],
            width: u32,
            height: u32
        }),
        layout!(CameraPose {
            meta: FrameMeta,
            intrinsics: Intrinsics,
            rotation: [f64; 9],
            translation: [f64; 3]
        }),
        layout!(CropHeader {
            meta: FrameMeta,
            source_box: PixelBox,
            square_cx: f32,
            square_cy: f32,
            square_side: f32,
            class: u32,
            track_id: u64,
            frame_width: u32,
            frame_height: u32,
        }),
        layout!(Heading {
            meta: FrameMeta,
            source_box: PixelBox,
            class: u32,
            raw: [f32; 2],
            theta_image: f32,
            confidence: f32,
            track_id: u64,
            model_id: u64,
        }),
        layout!(ActorPose {
            meta: FrameMeta,
            x: f64,
            y: f64,
            theta_world: f64,
            covariance: [f64; 9],
            velocity: [f64; 2],
            range_m: f64,
            theta_image: f32,
            confidence: f32,
            source_box: PixelBox,
            class: u32,
            status: u32,
            track_id: u64,
        }),
        layout!(GroundTruth {
            meta: FrameMeta,
            x: f64,
            y: f64,
            theta_world: f64,
            theta_image: f64,
            range_m: f64,
            rect: PixelBox,
            class: u32,
            visible: u32,
        }),
        layout!(StageStats {
            stage: u32,
            state: u32,
            pid: u32,
            restarts: u32,
            stamp_ns: u64,
            received: u64,
            published: u64,
            dropped: u64,
            errors: u64,
            skipped: u64,
            last_seq: u64,
            epoch_ns: u64,
            work_p50_ns: u64,
            work_p99_ns: u64,
            latency_p50_ns: u64,
            latency_p99_ns: u64,
        }),
    ]
}

/// One publish-subscribe service of an instance and its companion event
/// service (same name).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceContract {
    /// The name after `<prefix>/`.
    pub leaf: &'static str,
    /// iceoryx2 type name of the payload (of the slice's element for
    /// `frames` and `crops`).
    pub payload: &'static str,
    /// Whether the payload is a slice (`[u8]`, `[f32]`) of that element.
    pub slice: bool,
    /// iceoryx2 type name of the user header (`()` for none).
    pub user_header: &'static str,
    /// The queue sizes every opener must accept.
    pub spec: ServiceSpec,
}

impl ServiceContract {
    fn new<P: ZeroCopySend, H: ZeroCopySend>(
        leaf: &'static str,
        slice: bool,
        spec: ServiceSpec,
    ) -> Self {
        ServiceContract {
            leaf,
            payload: type_name_of::<P>(),
            slice,
            user_header: type_name_of::<H>(),
            spec,
        }
    }
}

/// Every service of an instance, in data-flow order.
pub fn services() -> Vec<ServiceContract> {
    use ServiceContract as S;
    vec![
        S::new::<u8, FrameHeader>("frames", true, open::FRAMES),
        S::new::<Detections, ()>("detections", false, open::DETECTIONS),
        S::new::<CameraPose, ()>("camera_pose", false, open::CAMERA_POSE),
        S::new::<f32, CropHeader>("crops", true, open::CROPS),
        S::new::<Heading, ()>("headings", false, open::HEADINGS),
        S::new::<ActorPose, ()>("actor_pose", false, open::ACTOR_POSE),
        S::new::<StageStats, ()>("stats", false, open::STATS),
        S::new::<GroundTruth, ()>("ground_truth", false, open::GROUND_TRUTH),
    ]
}

/// The attribute every service carries: key and value.
pub fn layout_attribute() -> (&'static str, String) {
    (LAYOUT_ATTRIBUTE, LAYOUT_VERSION.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_in_order_inside_their_struct_and_never_overlap() {
        for t in types() {
            let mut end = 0;
            for f in &t.fields {
                assert!(f.offset >= end, "{}.{} overlaps", t.name, f.name);
                end = f.offset + f.size;
            }
            assert!(end <= t.size && t.size % t.align == 0, "{}", t.name);
            assert!(t.type_name.starts_with("hde::") && t.type_name.ends_with("@1"));
        }
    }

    #[test]
    fn every_payload_of_a_service_is_described() {
        let names: Vec<_> = types().iter().map(|t| t.type_name).collect();
        for s in services() {
            for ty in [s.payload, s.user_header] {
                assert!(
                    names.contains(&ty) || ["u8", "f32", "()"].contains(&ty),
                    "{}: {ty}",
                    s.leaf
                );
            }
        }
        let pose = types().into_iter().find(|t| t.name == "ActorPose").unwrap();
        assert_eq!((pose.size, pose.align), (224, 8));
        assert_eq!(pose.field("status").map(|f| f.offset), Some(212));
    }
}
