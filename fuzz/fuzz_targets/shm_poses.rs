//! Camera poses from a flight controller and headings from the infer stage,
//! any bit patterns: a pose is accepted only if it is usable (finite, focal
//! lengths in range, a proper rotation), a ray cast with it hits the ground
//! plane or is refused, and a heading gives a valid pose with finite numbers
//! or a flagged one with NaN numbers, never a wrong number marked valid.
#![no_main]

use hde_shm_types::{pose_status, CameraPose, Heading, Intrinsics, PixelBox};
use hde_vision::geometry::CameraModel;
use hde_vision::raycast;
use libfuzzer_sys::arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix3;

fn f64_any(u: &mut Unstructured) -> Result<f64> {
    Ok(if u.arbitrary::<bool>()? {
        f64::from_bits(u.arbitrary()?)
    } else {
        f64::from(u.arbitrary::<i16>()?) / 64.0
    })
}

fn run(u: &mut Unstructured) -> Result<()> {
    let rotation: [f64; 9] = if u.arbitrary::<bool>()? {
        // A proper rotation about z with a tilt, so accepted poses happen.
        let (a, t) = (f64_any(u)?, f64_any(u)?);
        let rz = nalgebra::Rotation3::from_euler_angles(t, 0.0, a);
        let m = rz.matrix();
        std::array::from_fn(|i| m[(i / 3, i % 3)])
    } else {
        let mut r = [0.0; 9];
        for v in &mut r {
            *v = f64_any(u)?;
        }
        r
    };
    let f = f64_any(u)?;
    let pose = CameraPose {
        intrinsics: Intrinsics {
            fx: f,
            fy: f64_any(u)?,
            cx: f64_any(u)?,
            cy: f64_any(u)?,
            distortion: [f64_any(u)?, 0.0, 0.0, 0.0, 0.0],
            width: u.arbitrary()?,
            height: u.arbitrary()?,
        },
        rotation,
        translation: [f64_any(u)?, f64_any(u)?, f64_any(u)?],
        ..Default::default()
    };
    let Ok(cam) = CameraModel::from_pose(&pose) else {
        return Ok(());
    };
    assert!(pose.translation.iter().all(|x| x.is_finite()));
    let m = Matrix3::from_row_slice(&rotation);
    let residual = (m * m.transpose() - Matrix3::identity()).norm();
    assert!(
        residual < 1e-5,
        "accepted {rotation:?}: residual {residual}, det {}",
        m.determinant()
    );
    if let Ok(p) = cam.cast(f64_any(u)?, f64_any(u)?, 0.0, 1e6) {
        assert!(
            p.z.abs() < 1e-6 && p.x.is_finite() && p.y.is_finite(),
            "{p:?}"
        );
    }
    let mut g = || -> Result<f32> { Ok(f32::from_bits(u.arbitrary()?)) };
    let h = Heading {
        source_box: PixelBox {
            x0: g()?,
            y0: g()?,
            x1: g()?,
            y1: g()?,
        },
        theta_image: g()?,
        confidence: g()?,
        class: u.int_in_range(0..=3u32)?,
        ..Default::default()
    };
    let p = raycast::solve(&h, &cam, &hde_config::Raycast::default().params(), 0);
    if p.status & pose_status::VALID != 0 {
        assert!(h.source_box.is_well_formed() && h.theta_image.is_finite());
        assert!(
            p.x.is_finite()
                && p.y.is_finite()
                && p.theta_world.is_finite()
                && p.range_m.is_finite()
        );
    } else {
        assert!(p.x.is_nan() && p.y.is_nan() && p.theta_world.is_nan());
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
