//! The formula against segment files measured with iceoryx2 0.10 on
//! x86-64: `hde run` in a private mount namespace with a 1 GiB tmpfs on
//! `/dev/shm`, the file sizes (`ls -l`) while it ran. Synthetic scene at
//! 640x480 (defaults): frames 27 652 103, crops 14 161 167, stats 87 070
//! (one per stage), actor_pose 80 466, detections 48 702, ground_truth
//! 48 030, camera_pose 40 738, headings 7 374, and a 148-byte management
//! file beside each of frames and crops; 42 386 860 bytes of data segments
//! in all. Frames at 1920x1080: 186 628 103; at 320x240: 6 916 103, and
//! grown to 1920x1080 mid-stream (a GStreamer `concat` of the two sizes):
//! 251 658 503.

use std::path::PathBuf;

use super::*;

/// A measured resizable segment: the data file plus its management file.
fn resizable(data: u64) -> u64 {
    data + RESIZABLE_MGMT
}

#[test]
fn the_frames_segment_matches_the_measured_files() {
    assert_eq!(frames_segment(640 * 480 * 3), resizable(27_652_103));
    assert_eq!(frames_segment(1920 * 1080 * 3), resizable(186_628_103));
    assert_eq!(frames_segment(320 * 240 * 3), resizable(6_916_103));
    // 30 chunks of header (48) + FrameHeader (80) + pixels.
    assert_eq!(samples(&open::FRAMES), 30);
    assert_eq!(frames_chunk(640 * 480 * 3).size(), 128 + 921_600);
}

#[test]
fn every_other_segment_matches_the_measured_files() {
    let cfg = Config::default();
    let mut got: Vec<(&str, u64)> = pipeline_others(&cfg)
        .iter()
        .map(|s| (s.service, s.bytes))
        .collect();
    got.sort();
    let mut want = vec![
        ("actor_pose", 80_466),
        ("camera_pose", 40_738),
        ("crops", resizable(14_161_167)),
        ("detections", 48_702),
        ("ground_truth", 48_030),
        ("headings", 7_374),
        ("stats", 87_070),
        ("stats", 87_070),
        ("stats", 87_070),
        ("stats", 87_070),
    ];
    want.sort();
    assert_eq!(got, want);
    let all = total(&pipeline_others(&cfg)) + frames_segment(640 * 480 * 3);
    assert_eq!(all, 42_386_860 + 2 * RESIZABLE_MGMT);
}

#[test]
fn a_frame_size_growing_mid_stream_takes_a_power_of_two_segment() {
    let start = frames_chunk(320 * 240 * 3);
    // Smaller or equal frames fit in the chunk: no new segment.
    assert_eq!(grown_frames_chunk(start, 320 * 240 * 3), None);
    assert_eq!(grown_frames_chunk(start, 160 * 120 * 3), None);
    let grown = grown_frames_chunk(start, 1920 * 1080 * 3).unwrap();
    assert_eq!(grown.size(), 8 << 20);
    assert_eq!(
        resizable_segment(&open::FRAMES, grown),
        resizable(251_658_503)
    );
    let need = Need::growth(start, (320, 240), (1920, 1080), 1920 * 1080 * 3).unwrap();
    assert_eq!(need.bytes(), resizable(251_658_503));
    assert!(need.what.contains("1920x1080") && need.what.contains("was 320x240"));
    assert_eq!(
        Need::growth(start, (320, 240), (160, 120), 160 * 120 * 3),
        None
    );
}

#[test]
fn a_real_source_counts_the_detector_and_no_frames_before_the_first_one() {
    let mut cfg = Config::default();
    cfg.source.uri = "file:clip.avi".into();
    cfg.camera.pose = hde_config::CameraPose::Static;
    let need = Need::pipeline(&cfg);
    assert_eq!(need.frames, None);
    let services: Vec<&str> = pipeline_others(&cfg).iter().map(|s| s.service).collect();
    assert_eq!(services.iter().filter(|s| **s == "stats").count(), 5);
    assert!(!services.contains(&"ground_truth"));
    assert!(services.contains(&"detections") && services.contains(&"camera_pose"));
    let capture = Need::capture(&cfg, (640, 480), 640 * 480 * 3);
    assert_eq!(
        capture.bytes(),
        frames_segment(640 * 480 * 3) + 40_738 + 87_070
    );
}

fn space(free_mib: u64, total_mib: u64) -> Space {
    Space {
        dir: PathBuf::from("/dev/shm"),
        free: free_mib << 20,
        total: total_mib << 20,
        pending: 0,
        device: 1,
    }
}

fn at(w: u32, h: u32) -> Config {
    let mut cfg = Config::default();
    cfg.synthetic.width = w;
    cfg.synthetic.height = h;
    cfg
}

#[test]
fn full_hd_in_16_mib_is_refused_in_one_line_naming_both_numbers_and_the_fixes() {
    let need = Need::pipeline(&at(1920, 1080));
    let err = judge(&need, &space(16, 16), None).unwrap_err();
    assert_eq!(err.place, Place::Shm);
    assert_eq!(err.need, need.bytes());
    let line = err.to_string();
    assert!(!line.contains('\n'), "{line}");
    assert!(line.contains("the pipeline at 1920x1080"), "{line}");
    assert!(
        line.contains(&format!("needs {}", mib(need.bytes()))),
        "{line}"
    );
    assert!(line.contains("16.0 MiB free (of 16.0 MiB)"), "{line}");
    // The crops alone take 13.5 MiB: no frame size fits in 16 MiB.
    assert_eq!(err.fits, None);
    assert!(!line.contains("would fit"), "{line}");
    assert!(line.contains("--shm-size=256m"), "{line}");
    assert!(
        line.contains("mount -o remount,size=256m /dev/shm"),
        "{line}"
    );
}

#[test]
fn the_largest_common_size_that_fits_is_offered() {
    // Docker's default 64 MiB: 1080p needs ~202 MiB, 960x540 fits.
    let err = judge(&Need::pipeline(&at(1920, 1080)), &space(64, 64), None).unwrap_err();
    assert_eq!(err.fits, Some((960, 540)));
    assert!(judge(&Need::pipeline(&at(960, 540)), &space(64, 64), None).is_ok());
    assert!(judge(&Need::pipeline(&at(640, 480)), &space(64, 64), None).is_ok());
    // 4K in 64 MiB (the second case).
    assert!(judge(&Need::pipeline(&at(3840, 2160)), &space(64, 64), None).is_err());
}

#[test]
fn what_existing_segments_will_still_take_counts_against_the_free_space() {
    let need = Need::capture(&at(640, 480), (640, 480), 640 * 480 * 3);
    let mut s = space(40, 64);
    assert!(judge(&need, &s, None).is_ok());
    s.pending = 20 << 20;
    let err = judge(&need, &s, None).unwrap_err();
    assert_eq!(err.need, need.bytes() + (20 << 20));
    assert!(err
        .to_string()
        .contains("20.0 MiB that segments already created"));
}

#[test]
fn iceoryx2s_root_path_is_checked_on_its_own_file_system_or_added_to_dev_shm() {
    let need = Need::pipeline(&at(640, 480));
    let shm = space(64, 64);
    let mut root = space(0, 1);
    root.dir = PathBuf::from("/tmp/iceoryx2");
    root.device = 2;
    root.free = 100 << 10;
    let err = judge(&need, &shm, Some(&root)).unwrap_err();
    assert_eq!(err.place, Place::Root);
    assert!(err.to_string().starts_with("/tmp/iceoryx2 is too small"));
    // On /dev/shm's file system its files count there.
    root.device = shm.device;
    assert!(judge(&need, &shm, Some(&root)).is_ok());
    let tight = Space {
        free: need.bytes() + ROOT_BYTES / 2,
        ..shm.clone()
    };
    assert!(judge(&need, &tight, Some(&root)).is_err());
    assert!(judge(&need, &tight, None).is_ok());
}

#[test]
fn the_suggested_size_rounds_up_to_64_mib() {
    assert_eq!(space::suggest(0, 1), 64);
    assert_eq!(space::suggest(0, 64 << 20), 64);
    assert_eq!(space::suggest(10 << 20, 200 << 20), 256);
}

#[test]
fn the_space_of_a_real_folder_is_read() {
    let s = Space::read(std::path::Path::new("/nonexistent-hde/deeper"), "").unwrap();
    assert_eq!(s.dir, PathBuf::from("/"));
    assert!(s.total >= s.free && s.total > 0);
}
