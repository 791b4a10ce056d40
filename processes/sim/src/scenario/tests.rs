//! The shipped scenario files, file errors, and the grasp rule.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};
use std::time::Duration;

use momac_types::config::{
    ControllerConfig, RobotConfig, Source, load_controller, load_rig, load_robot,
};
use momac_types::geometry::frames::world_from_vehicle;
use momac_types::geometry::{ArmGeometry, Camera, JointAngles, Pixel, Pose2, StereoRig};
use nalgebra::{Point3, Vector3};

use super::*;

const DEFAULT_TEXT: &str = include_str!("../../../../config/scenarios/static-1500-ahead.toml");

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// The shipped scenario files, sorted by name.
fn shipped() -> Vec<PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(config_dir().join("scenarios"))
        .expect("config/scenarios exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

/// The 1-based line of the first line of `text` containing `needle`.
fn line_with(text: &str, needle: &str) -> usize {
    1 + text
        .lines()
        .position(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("`{needle}` not in the text"))
}

fn parse(text: &str) -> Result<Scenario, momac_types::config::ConfigError> {
    parse_scenario(text, Path::new("test.toml"))
}

// ---------------------------------------------------------------- the shipped files

#[test]
fn the_required_scenarios_are_all_shipped_and_parse() {
    let names: Vec<String> = shipped()
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for wanted in [
        "static-1500-ahead",
        "static-1000-left",
        "static-1200-right",
        "static-800-ahead",
        "elongated-1200",
        "line-1500",
        "circle-1500",
        "distractor-1500",
    ] {
        assert!(names.iter().any(|n| n == wanted), "{wanted} missing");
    }
    let robot = load_robot(config_dir().join("robot.toml")).unwrap();
    for path in shipped() {
        let s = load_scenario_for(&path, &robot).unwrap_or_else(|e| panic!("{e}"));
        let stem = path.file_stem().unwrap().to_string_lossy();
        assert_eq!(
            s.name,
            stem,
            "{}: name must be the file's stem",
            path.display()
        );
        assert_eq!(s.time_limit, Duration::from_secs(60), "{stem}");
        assert!(!s.description.is_empty(), "{stem}");
        // The shipped moving targets move at most 50 mm/s.
        assert!(s.motion.speed_mm_s() <= 50.0, "{stem}");
    }
    assert!(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(DEFAULT_SCENARIO_PATH)
            .is_file()
    );
}

#[test]
fn shipped_kinds_are_what_their_names_say() {
    for path in shipped() {
        let s = load_scenario(&path).unwrap();
        let name = s.name.as_str();
        let is_static = matches!(s.motion, Motion::Static);
        match name.split('-').next().unwrap() {
            "static" => assert!(is_static && s.distractors.is_empty(), "{name}"),
            "elongated" => {
                assert!(is_static, "{name}");
                let TargetShape::Elongated { axis, .. } = s.target.shape else {
                    panic!("{name} is not elongated")
                };
                assert!((axis[2] - 1.0).abs() < 1e-12, "{name}: vertical");
                // The grasp wants the gripper pointing down (eq 3.44), not any pitch.
                assert!((s.grasp.pitch_rad + FRAC_PI_2).abs() < 1e-12, "{name}");
                assert!(s.grasp.pitch_tolerance_rad < 0.5, "{name}");
            }
            "line" => assert!(matches!(s.motion, Motion::Line { .. }), "{name}"),
            "circle" => assert!(matches!(s.motion, Motion::Circle { .. }), "{name}"),
            "distractor" => assert!(is_static && !s.distractors.is_empty(), "{name}"),
            other => panic!("unexpected scenario family {other}"),
        }
    }
}

/// The frame chain `F0 → Fv → Fm → FL`: a world point in the left camera frame.
fn world_to_left(rig: &StereoRig, robot: &RobotConfig, pose: Pose2, p: [f64; 3]) -> Point3<f64> {
    let arm_in_world = world_from_vehicle(pose) * robot.mount().vehicle_from_arm();
    rig.arm_to_left(&arm_in_world.inverse_transform_point(&Point3::from(p)))
}

/// The pixel of `p` (camera frame) if it is in front and at least `margin_px` inside the image.
fn inside(cam: &Camera, p: &Point3<f64>, margin_px: f64) -> Option<Pixel> {
    let px = cam.project(p)?;
    let ok = px.u - margin_px >= -0.5
        && px.v - margin_px >= -0.5
        && px.u + margin_px <= cam.width_px as f64 - 0.5
        && px.v + margin_px <= cam.height_px as f64 - 0.5;
    ok.then_some(px)
}

/// Where every bright thing of `s` (the target, both tips of an elongated one, each
/// distractor) lands in the left and right images at t = 0, seen from the robot's start pose;
/// an error unless each is in front of both cameras, at least its own image radius + 2 px
/// inside both 640×480 images, and at least `min_radius_px` in radius.
fn start_view(
    s: &Scenario,
    robot: &RobotConfig,
    rig: &StereoRig,
    min_radius_px: f64,
) -> Result<Vec<(&'static str, Pixel, Pixel)>, String> {
    let name = &s.name;
    let pose = s.robot_start;
    let centre = s.target_position_at(0.0);
    let r = s.target.shape.radius_mm();
    let mut spots = vec![("target", centre, r)];
    if let TargetShape::Elongated {
        length_mm, axis, ..
    } = s.target.shape
    {
        let half = 0.5 * length_mm - r;
        for sign in [-1.0, 1.0] {
            let tip = [0, 1, 2].map(|i| centre[i] + sign * half * axis[i]);
            spots.push(("target tip", tip, r));
        }
    }
    for d in &s.distractors {
        spots.push(("distractor", d.position_mm, d.radius_mm));
    }
    let mut out = Vec::new();
    for (what, p, radius_mm) in &spots {
        let left = world_to_left(rig, robot, pose, *p);
        let right = rig.to_right(&left);
        let mut px = [Pixel::new(0.0, 0.0); 2];
        for (k, (cam_name, cam, q)) in [("left", &rig.left, left), ("right", &rig.right, right)]
            .into_iter()
            .enumerate()
        {
            let radius_px = cam.fx_px * radius_mm / q.z;
            px[k] = inside(cam, &q, radius_px + 2.0).ok_or_else(|| {
                format!(
                    "{name}: {what} at {p:?} is not inside the {cam_name} image: {:?}",
                    cam.project(&q)
                )
            })?;
            if radius_px < min_radius_px {
                return Err(format!(
                    "{name}: {what} only {radius_px:.1} px in the {cam_name} image"
                ));
            }
        }
        out.push((*what, px[0], px[1]));
    }
    Ok(out)
}

#[test]
fn the_view_check_fails_off_screen_and_for_tiny_targets() {
    let dir = config_dir();
    let robot = load_robot(dir.join("robot.toml")).unwrap();
    let rig = load_rig(dir.join("rig.toml")).unwrap();
    let mut s = parse(DEFAULT_TEXT).unwrap();
    assert!(start_view(&s, &robot, &rig, 2.0).is_ok());
    // 35° to the left at 1 m: outside the right camera's image (and the left's).
    s.target.start_mm = [
        150.0 + 1000.0 * 35f64.to_radians().cos(),
        1000.0 * 35f64.to_radians().sin(),
        150.0,
    ];
    let err = start_view(&s, &robot, &rig, 2.0).unwrap_err();
    assert!(err.contains("not inside"), "{err}");
    // Behind the robot.
    s.target.start_mm = [-1000.0, 0.0, 150.0];
    assert!(start_view(&s, &robot, &rig, 2.0).is_err());
    // Too small to segment (1 mm at 1.5 m: under a pixel).
    let mut s = parse(DEFAULT_TEXT).unwrap();
    s.target.shape = TargetShape::Sphere { radius_mm: 1.0 };
    let err = start_view(&s, &robot, &rig, 2.0).unwrap_err();
    assert!(err.contains("only"), "{err}");
    // A distractor off screen is caught too.
    let mut s = parse(DEFAULT_TEXT).unwrap();
    s.distractors.push(Distractor {
        position_mm: [1650.0, 0.0, 1500.0],
        radius_mm: 10.0,
    });
    let err = start_view(&s, &robot, &rig, 2.0).unwrap_err();
    assert!(err.contains("distractor"), "{err}");
}

/// Words of a scenario name that say it is hard on purpose: out of view at the start, out of
/// reach, named for its speed rather than its distance.
const HARD_WORDS: [&str; 3] = ["behind", "unreachable", "crossing"];

/// Each hard scenario is hard the way its name says: `behind` starts out of both images
/// (the search must find it), `unreachable` stays above the heights the arm reaches in view
/// (SPEC §1, 40–310 mm), `crossing` starts in view and moves at the speed its name gives.
#[test]
fn hard_scenarios_are_hard_as_their_names_say() {
    let dir = config_dir();
    let robot = load_robot(dir.join("robot.toml")).unwrap();
    let rig = load_rig(dir.join("rig.toml")).unwrap();
    let controller: ControllerConfig = load_controller(dir.join("controller.toml")).unwrap();
    let min_radius_px = (controller.segment.min_area_px() as f64 / PI).sqrt();
    let mut seen = [false; HARD_WORDS.len()];
    for path in shipped() {
        let s = load_scenario(&path).unwrap();
        let name = s.name.clone();
        let view = start_view(&s, &robot, &rig, min_radius_px);
        if name.contains("behind") {
            seen[0] = true;
            assert!(view.is_err(), "{name} starts in view: {view:?}");
        } else if name.contains("unreachable") {
            seen[1] = true;
            let steps = (s.time_limit.as_secs_f64() * 10.0) as usize;
            for k in 0..=steps {
                let z = s.target_position_at(k as f64 * 0.1)[2];
                assert!(z > 310.0, "{name}: z = {z} at {} s", k as f64 * 0.1);
            }
        } else if name.contains("crossing") {
            seen[2] = true;
            view.unwrap_or_else(|e| panic!("{e}"));
            let speed: f64 = name
                .split('-')
                .filter_map(|t| t.parse().ok())
                .next_back()
                .expect("a speed in the name");
            let Motion::Line { speed_mm_s, .. } = s.motion else {
                panic!("{name} is not a line")
            };
            assert!(
                (speed_mm_s - speed).abs() < 1e-9,
                "{name}: {speed_mm_s} mm/s"
            );
        }
    }
    assert_eq!(seen, [true; HARD_WORDS.len()], "a hard scenario is missing");
}

/// SPEC §1: each shipped target (and every distractor) is inside both 640×480
/// images at t = 0, seen from the robot's start pose through the shipped rig; the start
/// distance and bearing are what the name says; the LED is on its stand at a height the arm
/// reaches at the stopping distance; it is big enough to segment; an elongated one looks
/// elongated. Scenarios named for what makes them hard ([`HARD_WORDS`]) break one of these
/// on purpose and are checked by [`hard_scenarios_are_hard_as_their_names_say`].
#[test]
fn shipped_targets_start_inside_both_images_at_the_named_distance() {
    let dir = config_dir();
    let robot = load_robot(dir.join("robot.toml")).unwrap();
    let rig = load_rig(dir.join("rig.toml")).unwrap();
    let controller: ControllerConfig = load_controller(dir.join("controller.toml")).unwrap();
    let min_radius_px = (controller.segment.min_area_px() as f64 / PI).sqrt();
    for path in shipped() {
        let s = load_scenario(&path).unwrap();
        let name = s.name.clone();
        if HARD_WORDS.iter().any(|w| name.contains(w)) {
            continue;
        }
        let pose = s.robot_start;
        let arm_in_world = world_from_vehicle(pose) * robot.mount().vehicle_from_arm();

        let pixels = start_view(&s, &robot, &rig, min_radius_px).unwrap_or_else(|e| panic!("{e}"));
        let centre = s.target_position_at(0.0);
        let r = s.target.shape.radius_mm();

        // Distance and bearing from the arm base on the floor (d_T of SPEC §5).
        let in_arm = arm_in_world.inverse_transform_point(&Point3::from(centre));
        let d_t = in_arm.x.hypot(in_arm.z);
        let bearing_deg = (-in_arm.z).atan2(in_arm.x).to_degrees(); // z of Fm is to the right
        let named: f64 = name
            .split('-')
            .find_map(|t| t.parse().ok())
            .expect("a distance in the name");
        assert!(
            (d_t - named).abs() <= 10.0,
            "{name}: starts {d_t:.1} mm from the arm base"
        );
        match name.split('-').nth(2) {
            Some("left") => assert!(bearing_deg >= 5.0, "{name}: bearing {bearing_deg:.1}°"),
            Some("right") => assert!(bearing_deg <= -5.0, "{name}: bearing {bearing_deg:.1}°"),
            Some("ahead") | None => {
                assert!(
                    bearing_deg.abs() <= 5.0,
                    "{name}: bearing {bearing_deg:.1}°"
                )
            }
            Some(other) => panic!("{name}: unknown bearing word {other}"),
        }

        eprintln!(
            "{name}: d_T {d_t:.0} mm, bearing {bearing_deg:+.1}°, z {:.0} mm, left/right px {:?}",
            centre[2],
            pixels
                .iter()
                .map(|(w, l, r)| format!("{w} ({:.0},{:.0})/({:.0},{:.0})", l.u, l.v, r.u, r.v))
                .collect::<Vec<_>>()
        );

        // SPEC §1: 40–310 mm above the floor, all through the run (moving ones too).
        let steps = (s.time_limit.as_secs_f64() * 10.0) as usize;
        for k in 0..=steps {
            let z = s.target_position_at(k as f64 * 0.1)[2];
            assert!(
                (40.0..=310.0).contains(&z),
                "{name}: z = {z} at {} s",
                k as f64 * 0.1
            );
        }

        // An elongated LED must read as elongated (segment's major/minor ratio threshold).
        if let TargetShape::Elongated {
            length_mm, axis, ..
        } = s.target.shape
        {
            let tips: Vec<_> = [-0.5, 0.5]
                .iter()
                .map(|f| {
                    let p = [0, 1, 2].map(|i| centre[i] + f * length_mm * axis[i]);
                    rig.left
                        .project(&world_to_left(&rig, &robot, pose, p))
                        .unwrap()
                })
                .collect();
            let length_px = (tips[1].u - tips[0].u).hypot(tips[1].v - tips[0].v);
            let left = world_to_left(&rig, &robot, pose, centre);
            let width_px = 2.0 * rig.left.fx_px * r / left.z;
            assert!(
                length_px / width_px >= controller.segment.elongation_ratio(),
                "{name}: {length_px:.1} px long, {width_px:.1} px wide"
            );
        }
    }
}

/// The distractors do not sit in the target's image rows: off to a side, not in the same
/// image row region.
#[test]
fn distractors_are_off_the_target_s_rows() {
    let dir = config_dir();
    let robot = load_robot(dir.join("robot.toml")).unwrap();
    let rig = load_rig(dir.join("rig.toml")).unwrap();
    let s = load_scenario(dir.join("scenarios/distractor-1500.toml")).unwrap();
    assert!(!s.distractors.is_empty());
    let row = |p: [f64; 3], r: f64| {
        let q = world_to_left(&rig, &robot, s.robot_start, p);
        (rig.left.project(&q).unwrap().v, rig.left.fy_px * r / q.z)
    };
    let (target_row, target_r) = row(s.target.start_mm, s.target.shape.radius_mm());
    for d in &s.distractors {
        let (v, r) = row(d.position_mm, d.radius_mm);
        assert!(
            (v - target_row).abs() > 4.0 * (r + target_r),
            "distractor at row {v:.0}, target at {target_row:.0}"
        );
    }
}

// ---------------------------------------------------------------- file errors

#[test]
fn a_camera_profile_key_is_carried_and_checked_against_sim_toml() {
    assert_eq!(parse(DEFAULT_TEXT).unwrap().camera_profile, None);
    let text = format!("camera_profile = \"lab\"\n{DEFAULT_TEXT}");
    assert_eq!(parse(&text).unwrap().camera_profile.as_deref(), Some("lab"));
    let profiles =
        momac_types::config::load_camera_profiles(config_dir().join("sim.toml")).unwrap();
    let source = momac_types::config::Source::from_text("test.toml", text);
    assert_eq!(profiles.for_scenario(&source).unwrap().0, "lab");
    let bad = format!("camera_profile = \"lba\"\n{DEFAULT_TEXT}");
    assert!(parse(&bad).is_ok(), "the name is sim.toml's to check");
    let err = profiles
        .for_scenario(&momac_types::config::Source::from_text("test.toml", bad))
        .unwrap_err();
    assert!(
        err.to_string().starts_with("test.toml:1: `camera_profile`"),
        "{err}"
    );
}

#[test]
fn an_unknown_key_names_its_line() {
    let text = DEFAULT_TEXT.replace("radius_mm = 10.0", "radius_mm = 10.0\ncolour = \"red\"");
    let err = parse(&text).unwrap_err();
    assert_eq!(
        err.problems[0].line,
        Some(line_with(&text, "colour")),
        "{err}"
    );
    assert!(err.to_string().contains("colour"), "{err}");
    assert!(err.to_string().starts_with("test.toml:"), "{err}");
}

#[test]
fn a_bad_value_names_key_and_line() {
    let text = DEFAULT_TEXT.replace("radius_mm = 10.0", "radius_mm = -1.0");
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("target.radius_mm"), "{err}");
    let line = line_with(&text, "radius_mm = -1.0");
    assert!(
        err.to_string()
            .contains(&format!("test.toml:{line}: `target.radius_mm`: ")),
        "{err}"
    );
}

#[test]
fn a_wrong_type_names_its_line() {
    let text = DEFAULT_TEXT.replace("time_limit_s = 60.0", "time_limit_s = \"a minute\"");
    let err = parse(&text).unwrap_err();
    assert_eq!(
        err.problems[0].line,
        Some(line_with(&text, "a minute")),
        "{err}"
    );
}

#[test]
fn an_unknown_kind_names_its_line() {
    let text = DEFAULT_TEXT.replace("kind = \"static\"", "kind = \"spiral\"");
    let err = parse(&text).unwrap_err();
    assert_eq!(
        err.problems[0].line,
        Some(line_with(&text, "spiral")),
        "{err}"
    );
    assert!(err.to_string().contains("spiral"), "{err}");
}

#[test]
fn keys_of_another_kind_and_missing_keys_are_named() {
    // A line needs to_mm, speed_mm_s and repeat; centre_mm belongs to circles.
    let text = DEFAULT_TEXT.replace(
        "kind = \"static\"",
        "kind = \"line\"\nspeed_mm_s = 20.0\ncentre_mm = [0.0, 0.0]",
    );
    let err = parse(&text).unwrap_err();
    let s = err.to_string();
    let centre_line = line_with(&text, "centre_mm");
    assert!(
        s.contains(&format!(
            "test.toml:{centre_line}: `motion.centre_mm`: is not used"
        )),
        "{s}"
    );
    let kind_line = line_with(&text, "kind = \"line\"");
    assert!(
        s.contains(&format!("test.toml:{kind_line}: `motion.kind`")),
        "{s}"
    );
    assert!(
        s.contains("needs `motion.to_mm`") && s.contains("needs `motion.repeat`"),
        "{s}"
    );
    assert!(!s.contains("needs `motion.speed_mm_s`"), "{s}");
}

#[test]
fn every_problem_is_reported_at_once() {
    let text = DEFAULT_TEXT
        .replace("radius_mm = 10.0", "radius_mm = 0.0")
        .replace("tolerance_mm = 20.0", "tolerance_mm = -3.0")
        .replace("heading_deg = 0.0", "heading_deg = 1000.0");
    let err = parse(&text).unwrap_err();
    for key in [
        "target.radius_mm",
        "grasp.tolerance_mm",
        "robot.start.heading_deg",
    ] {
        assert!(err.mentions(key), "{key} not in {err}");
    }
    assert!(err.problems.iter().all(|p| p.line.is_some()), "{err}");
}

#[test]
fn a_target_too_fast_to_catch_is_refused() {
    let moving =
        "kind = \"line\"\nto_mm = [1650.0, 400.0, 150.0]\nspeed_mm_s = 150.0\nrepeat = false";
    let text = DEFAULT_TEXT.replace("kind = \"static\"", moving);
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("motion.speed_mm_s"), "{err}");
    assert_eq!(
        err.problems[0].line,
        Some(line_with(&text, "speed_mm_s = 150"))
    );
    // The same at the bound is fine.
    let ok = text.replace(
        "speed_mm_s = 150.0",
        &format!("speed_mm_s = {MAX_TARGET_SPEED_MM_S:.1}"),
    );
    parse(&ok).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_target_under_the_floor_is_refused() {
    let text = DEFAULT_TEXT.replace("[1650.0, 39.0, 150.0]", "[1650.0, 39.0, 5.0]");
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("target.position_mm[2]"), "{err}");
    // A line that dips under the floor: its end is named.
    let moving =
        "kind = \"line\"\nto_mm = [1650.0, 400.0, -50.0]\nspeed_mm_s = 10.0\nrepeat = false";
    let text = DEFAULT_TEXT.replace("kind = \"static\"", moving);
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("motion.to_mm[2]"), "{err}");
}

#[test]
fn sphere_and_elongated_keys_are_checked() {
    let text = DEFAULT_TEXT.replace(
        "radius_mm = 10.0",
        "radius_mm = 10.0\naxis = [0.0, 0.0, 1.0]",
    );
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("target.axis"), "{err}");
    assert_eq!(err.problems[0].line, Some(line_with(&text, "axis =")));

    let elongated = DEFAULT_TEXT.replace("shape = \"sphere\"", "shape = \"elongated\"");
    let err = parse(&elongated).unwrap_err();
    assert!(err.to_string().contains("needs `length_mm`"), "{err}");
    assert!(err.to_string().contains("needs `axis`"), "{err}");

    // Too short to be elongated; a zero axis.
    let bad = elongated.replace(
        "radius_mm = 10.0",
        "radius_mm = 10.0\nlength_mm = 15.0\naxis = [0.0, 0.0, 0.0]",
    );
    let err = parse(&bad).unwrap_err();
    assert!(
        err.mentions("target.length_mm") && err.mentions("target.axis"),
        "{err}"
    );

    // A valid one: the axis is normalised.
    let good = elongated.replace(
        "radius_mm = 10.0",
        "radius_mm = 10.0\nlength_mm = 60.0\naxis = [0.0, 3.0, 4.0]",
    );
    let s = parse(&good).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.target.shape.axis(), Some([0.0, 0.6, 0.8]));
}

#[test]
fn distractor_problems_name_their_table_in_the_array() {
    let text = std::fs::read_to_string(config_dir().join("scenarios/distractor-1500.toml"))
        .unwrap()
        .replace("radius_mm = 7.0\n", "radius_mm = 0.0\n");
    // 7.0 is the second distractor's radius only.
    assert_eq!(text.matches("radius_mm = 0.0\n").count(), 1);
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("distractors[1].radius_mm"), "{err}");
    let last = text
        .lines()
        .collect::<Vec<_>>()
        .iter()
        .rposition(|l| l.contains("radius_mm = 0.0"))
        .unwrap()
        + 1;
    assert_eq!(err.problems[0].line, Some(last), "{err}");
}

#[test]
fn a_missing_key_is_an_error() {
    let text = DEFAULT_TEXT.replace("distractors = []", "");
    let err = parse(&text).unwrap_err();
    assert!(err.to_string().contains("distractors"), "{err}");
    let text = DEFAULT_TEXT.replace("pitch_tolerance_deg = 180.0", "");
    let err = parse(&text).unwrap_err();
    assert!(err.to_string().contains("pitch_tolerance_deg"), "{err}");
}

#[test]
fn a_degenerate_circle_is_refused() {
    let circle =
        "kind = \"circle\"\ncentre_mm = [1650.0, 39.0]\nspeed_mm_s = 10.0\ndirection = \"cw\"";
    let text = DEFAULT_TEXT.replace("kind = \"static\"", circle);
    let err = parse(&text).unwrap_err();
    assert!(err.mentions("motion.centre_mm"), "{err}");
    assert_eq!(err.problems[0].line, Some(line_with(&text, "centre_mm")));
}

#[test]
fn arm_start_outside_the_potentiometer_range_is_refused_against_the_robot() {
    // θ1 = −170° is below eq 6.10's 0-count angle (−2.633 rad = −150.9°).
    let text = DEFAULT_TEXT.replace("[90.0, -135.0]", "[-170.0, -135.0]");
    let source = Source::from_text("test.toml", text.clone());
    let s = validate_scenario(&source).unwrap();
    let err = s.check_robot(&RobotConfig::default(), &source).unwrap_err();
    assert!(err.mentions("robot.arm_start_deg[0]"), "{err}");
    assert_eq!(
        err.problems[0].line,
        Some(line_with(&text, "arm_start_deg"))
    );
    assert_eq!(err.problems.len(), 1, "{err}");
}

// ---------------------------------------------------------------- the world and the grasp

const ARM: ArmGeometry = ArmGeometry::THESIS_ASSUMED;
const OPEN: f64 = 0.8;
const CLOSED: f64 = 0.0;

/// A static ball at `target` (F0) with the default file's grasp rule (20 mm, any pitch).
fn ball_at(target: [f64; 3]) -> Scenario {
    let mut s = parse(DEFAULT_TEXT).unwrap();
    s.target.start_mm = target;
    s
}

/// The robot at `pose` with its wrist put (by IK) on the arm-plane point (x, y) of Fm.
fn reaching(pose: Pose2, x: f64, y: f64, pitch: f64, roll: f64, fingers: f64) -> RobotTruth {
    let q = ARM.inverse(x, y).unwrap();
    RobotTruth {
        pose,
        joint_rad: [q.theta1_rad, q.theta2_rad],
        gripper_rad: [pitch, roll, fingers],
    }
}

/// Independently of `World`: the wrist in F0 by the frame formulas of SPEC §2 written out.
fn wrist_by_hand(r: &RobotTruth) -> [f64; 3] {
    let (x, y) = ARM.forward(JointAngles {
        theta1_rad: r.joint_rad[0],
        theta2_rad: r.joint_rad[1],
    });
    let (s, c) = r.pose.theta_rad.sin_cos();
    let forward = 150.0 + x; // Fm x is Fv x, offset by the mount
    [
        r.pose.x_mm + c * forward,
        r.pose.y_mm + s * forward,
        250.0 + y,
    ]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Vector3::from(a) - Vector3::from(b)).norm()
}

#[test]
fn closing_at_the_target_grasps_and_it_follows_the_wrist() {
    // Wrist at (400, 100) in the arm plane: F0 (550, 0, 350) for a robot at the origin.
    let mut world = World::new(&ball_at([550.0, 0.0, 350.0]), &RobotConfig::default());
    let mut r = reaching(Pose2::default(), 400.0, 100.0, 0.0, 0.0, OPEN);
    assert!(dist(world.gripper_world_mm(&r), [550.0, 0.0, 350.0]) < 1e-9);
    assert_eq!(world.step(0.0, &r), None);
    r.gripper_rad[2] = 0.3; // closing, not yet closed
    assert_eq!(world.step(0.01, &r), None);
    assert!(!world.is_grasped());
    r.gripper_rad[2] = 0.05;
    let event = world.step(0.02, &r);
    assert!(matches!(event, Some(GraspEvent::Grasped { distance_mm }) if distance_mm < 1e-9));
    assert!(world.is_grasped());

    // Drive, turn, move the arm, pitch and roll: the ball stays at the wrist.
    for k in 1..50 {
        let t = k as f64 * 0.1;
        let pose = Pose2 {
            x_mm: 30.0 * t,
            y_mm: -10.0 * t,
            theta_rad: 0.2 * t,
        };
        let r = reaching(
            pose,
            400.0 - 20.0 * t,
            100.0 - 30.0 * t,
            0.3 * t,
            -0.2 * t,
            CLOSED,
        );
        assert_eq!(world.step(t, &r), None);
        let expected = wrist_by_hand(&r);
        assert!(
            dist(world.target_world_mm(), expected) < 1e-9,
            "{t}: {:?} vs {expected:?}",
            world.target_world_mm()
        );
    }
}

#[test]
fn a_grasped_target_keeps_its_offset_in_the_gripper_frame() {
    // The ball 15 mm above the wrist; gripper level (absolute pitch 0) and unrolled, so its
    // frame's y axis is up: the offset is +15 along gripper y.
    let mut world = World::new(&ball_at([550.0, 0.0, 365.0]), &RobotConfig::default());
    let q = ARM.inverse(400.0, 100.0).unwrap();
    let level = -(q.theta1_rad + q.theta2_rad); // θ3 for absolute pitch 0
    let mut r = reaching(Pose2::default(), 400.0, 100.0, level, 0.0, OPEN);
    world.step(0.0, &r);
    r.gripper_rad[2] = CLOSED;
    assert!(
        matches!(world.step(0.1, &r), Some(GraspEvent::Grasped { distance_mm }) if (distance_mm - 15.0).abs() < 1e-9)
    );

    // Drive 100 mm forward: the ball moves 100 mm forward.
    r.pose.x_mm = 100.0;
    world.step(0.2, &r);
    assert!(dist(world.target_world_mm(), [650.0, 0.0, 365.0]) < 1e-9);

    // Pitch up by 90° (absolute pitch +π/2, gripper pointing up): gripper y points backwards.
    r.gripper_rad[0] = level + FRAC_PI_2;
    world.step(0.3, &r);
    assert!(
        dist(world.target_world_mm(), [650.0 - 15.0, 0.0, 350.0]) < 1e-9,
        "{:?}",
        world.target_world_mm()
    );

    // Level again and roll 90° about the gripper axis: gripper y turns to Fm's z (right, −y
    // of F0 for a robot facing +x).
    r.gripper_rad[0] = level;
    r.gripper_rad[1] = FRAC_PI_2;
    world.step(0.4, &r);
    assert!(dist(world.target_world_mm(), [650.0, -15.0, 350.0]) < 1e-9);

    // Turn the robot to face +y (about the world origin's vertical through its axle): the
    // wrist is now 550 mm along +y, the roll's "right" is +x.
    r.pose = Pose2 {
        x_mm: 0.0,
        y_mm: 0.0,
        theta_rad: FRAC_PI_2,
    };
    world.step(0.5, &r);
    assert!(dist(world.target_world_mm(), [15.0, 550.0, 350.0]) < 1e-9);
    // Throughout, 15 mm from the wrist.
    assert!((world.target_distance_mm(&r) - 15.0).abs() < 1e-9);
}

#[test]
fn closing_far_from_the_target_does_not_grasp() {
    let mut world = World::new(&ball_at([550.0, 0.0, 350.0]), &RobotConfig::default());
    // Wrist 25 mm short of the ball (tolerance 20 mm).
    let mut r = reaching(Pose2::default(), 375.0, 100.0, 0.0, 0.0, OPEN);
    world.step(0.0, &r);
    r.gripper_rad[2] = CLOSED;
    let event = world.step(0.1, &r);
    assert!(
        matches!(event, Some(GraspEvent::Missed { distance_mm, .. }) if (distance_mm - 25.0).abs() < 1e-9),
        "{event:?}"
    );
    assert!(!world.is_grasped());
    // Moving the arm away leaves the ball on its stand.
    let r = reaching(Pose2::default(), 300.0, 0.0, 0.0, 0.0, CLOSED);
    world.step(0.2, &r);
    assert_eq!(world.target_world_mm(), [550.0, 0.0, 350.0]);

    // Just inside the tolerance catches it.
    let mut world = World::new(&ball_at([550.0, 0.0, 350.0]), &RobotConfig::default());
    let mut r = reaching(Pose2::default(), 381.0, 100.0, 0.0, 0.0, OPEN);
    world.step(0.0, &r);
    r.gripper_rad[2] = CLOSED;
    assert!(matches!(
        world.step(0.1, &r),
        Some(GraspEvent::Grasped { .. })
    ));
}

#[test]
fn fingers_already_shut_do_not_pick_up_a_target() {
    let mut world = World::new(&ball_at([550.0, 0.0, 350.0]), &RobotConfig::default());
    // Closed from the first step on, far away; then the wrist moves onto the ball.
    let r = reaching(Pose2::default(), 300.0, 0.0, 0.0, 0.0, CLOSED);
    assert_eq!(world.step(0.0, &r), None);
    let r = reaching(Pose2::default(), 400.0, 100.0, 0.0, 0.0, CLOSED);
    assert_eq!(world.step(0.1, &r), None);
    assert!(!world.is_grasped());
}

#[test]
fn opening_releases_where_it_is_and_it_can_be_caught_again() {
    let mut world = World::new(&ball_at([550.0, 0.0, 350.0]), &RobotConfig::default());
    let mut r = reaching(Pose2::default(), 400.0, 100.0, 0.0, 0.0, OPEN);
    world.step(0.0, &r);
    r.gripper_rad[2] = CLOSED;
    world.step(0.1, &r);
    assert!(world.is_grasped());
    // Carry it 200 mm forward, then open.
    r.pose.x_mm = 200.0;
    world.step(0.2, &r);
    r.gripper_rad[2] = OPEN;
    assert_eq!(world.step(0.3, &r), Some(GraspEvent::Released));
    assert!(!world.is_grasped());
    assert!(dist(world.target_world_mm(), [750.0, 0.0, 350.0]) < 1e-9);
    // It stays there while the robot backs off.
    r.pose.x_mm = 0.0;
    world.step(0.4, &r);
    assert!(dist(world.target_world_mm(), [750.0, 0.0, 350.0]) < 1e-9);
    assert!(world.target_distance_mm(&r) > 150.0);
    // Come back and close on it: caught again.
    r.pose.x_mm = 200.0;
    world.step(0.5, &r);
    r.gripper_rad[2] = CLOSED;
    assert!(matches!(
        world.step(0.6, &r),
        Some(GraspEvent::Grasped { .. })
    ));
}

#[test]
fn an_untouched_target_follows_its_motion_and_a_caught_one_leaves_it() {
    let path = config_dir().join("scenarios/circle-1500.toml");
    let s = load_scenario(&path).unwrap();
    let mut world = World::new(&s, &RobotConfig::default());
    let traj = Trajectory::new(s.target.start_mm, &s.motion);
    let r = reaching(Pose2::default(), 300.0, 0.0, 0.0, 0.0, OPEN);
    for k in 0..100 {
        let t = k as f64 * 0.37;
        world.step(t, &r);
        assert_eq!(
            world.target_world_mm(),
            <[f64; 3]>::from(traj.position_at(t))
        );
        assert!((dist(world.target_world_mm(), [1650.0, 0.0, 150.0]) - 120.0).abs() < 1e-9);
    }
    // Park the robot so that its wrist is on the target at t = 40 s, and close.
    let t = 40.0;
    let p = traj.position_at(t);
    let pose = Pose2 {
        x_mm: p.x - 150.0 - 400.0,
        y_mm: p.y,
        theta_rad: 0.0,
    };
    let mut r = reaching(pose, 400.0, p.z - 250.0, 0.0, 0.0, OPEN);
    world.step(t, &r);
    r.gripper_rad[2] = CLOSED;
    assert!(matches!(
        world.step(t, &r),
        Some(GraspEvent::Grasped { .. })
    ));
    // Held: time passes, the circle does not move it.
    world.step(t + 5.0, &r);
    assert!(dist(world.target_world_mm(), p.into()) < 1e-9);
}

#[test]
fn an_elongated_target_needs_the_gripper_pointing_down() {
    let path = config_dir().join("scenarios/elongated-1200.toml");
    let mut s = load_scenario(&path).unwrap();
    // Put it where a robot at the origin reaches: arm plane (400, −100).
    s.target.start_mm = [550.0, 0.0, 150.0];
    let q = ARM.inverse(400.0, -100.0).unwrap();
    let level = -(q.theta1_rad + q.theta2_rad);

    // Level gripper (absolute pitch 0): missed, π/2 off.
    let mut world = World::new(&s, &RobotConfig::default());
    let mut r = reaching(Pose2::default(), 400.0, -100.0, level, 0.0, OPEN);
    world.step(0.0, &r);
    r.gripper_rad[2] = CLOSED;
    match world.step(0.1, &r) {
        Some(GraspEvent::Missed {
            distance_mm,
            pitch_error_rad,
        }) => {
            assert!(distance_mm < 1e-9);
            assert!((pitch_error_rad - FRAC_PI_2).abs() < 1e-9);
        }
        other => panic!("{other:?}"),
    }

    // Pointing down (absolute pitch −π/2): caught.
    let mut world = World::new(&s, &RobotConfig::default());
    let mut r = reaching(
        Pose2::default(),
        400.0,
        -100.0,
        level - FRAC_PI_2,
        0.0,
        OPEN,
    );
    world.step(0.0, &r);
    assert_eq!(world.target_axis(), Some([0.0, 0.0, 1.0]));
    r.gripper_rad[2] = CLOSED;
    assert!(matches!(
        world.step(0.1, &r),
        Some(GraspEvent::Grasped { .. })
    ));
    // Pitch the gripper level: the LED, along the gripper axis, turns with it to horizontal:
    // it pointed up, against the gripper's downward axis, so it now points backwards.
    r.gripper_rad[0] = level;
    world.step(0.2, &r);
    let a = world.target_axis().unwrap();
    assert!(dist(a, [-1.0, 0.0, 0.0]) < 1e-9, "{a:?}");
    let truth = world.truth(&r, 200_000_000, 1, [0.0; 2]);
    assert!(dist(truth.target_axis, [-1.0, 0.0, 0.0]) < 1e-9);
}

#[test]
fn truth_fills_every_field_with_finite_values() {
    let s = load_scenario(config_dir().join("scenarios/elongated-1200.toml")).unwrap();
    let mut world = World::new(&s, &RobotConfig::default());
    let r = RobotTruth {
        pose: Pose2 {
            x_mm: 12.0,
            y_mm: -3.0,
            theta_rad: 0.1,
        },
        joint_rad: [1.2, -2.0],
        gripper_rad: [0.3, -0.2, OPEN],
    };
    world.step(1.5, &r);
    let t = world.truth(&r, 1_500_000_000, 987_654_321, [1.5, -0.5]);
    assert_eq!(t.sim_time_ns, 1_500_000_000);
    assert_eq!(t.stamp_ns, 987_654_321);
    assert_eq!(t.robot_pose, [12.0, -3.0, 0.1]);
    assert_eq!(t.wheel_rad_s, [1.5, -0.5]);
    assert_eq!(t.joint_rad, [1.2, -2.0]);
    assert_eq!(t.gripper_rad, [0.3, -0.2, OPEN]);
    assert!(dist(t.gripper_world_mm, wrist_by_hand(&r)) < 1e-9);
    assert_eq!(t.target_world_mm, [1350.0, 0.0, 150.0]);
    assert_eq!(t.target_axis, [0.0, 0.0, 1.0]);
    assert!(!t.is_grasped());
    assert_eq!(t.trace, momac_types::msg::Trace::default());
    assert_eq!(t.reserved, [0; 6]);

    // A sphere reports a zero axis.
    let ball = World::new(&parse(DEFAULT_TEXT).unwrap(), &RobotConfig::default());
    assert_eq!(ball.truth(&r, 0, 0, [0.0; 2]).target_axis, [0.0; 3]);

    // NaN in: the last finite values out, and the grasp state untouched.
    let bad = RobotTruth {
        pose: Pose2 {
            x_mm: f64::NAN,
            ..r.pose
        },
        joint_rad: [f64::INFINITY, -2.0],
        gripper_rad: [0.3, f64::NAN, CLOSED],
    };
    assert_eq!(world.step(f64::NAN, &bad), None);
    assert_eq!(world.time_s(), 1.5);
    let t = world.truth(&bad, 2, 3, [f64::NAN, 1.0]);
    let all = t
        .robot_pose
        .iter()
        .chain(&t.wheel_rad_s)
        .chain(&t.joint_rad)
        .chain(&t.gripper_rad)
        .chain(&t.gripper_world_mm)
        .chain(&t.target_world_mm)
        .chain(&t.target_axis);
    for v in all {
        assert!(v.is_finite(), "{t:?}");
    }
    assert_eq!(t.robot_pose[0], 12.0);
    assert_eq!(t.joint_rad[0], 1.2);
    assert_eq!(t.wheel_rad_s, [0.0, 1.0]);
}

#[test]
fn truth_before_any_step_reports_the_start() {
    let s = load_scenario(config_dir().join("scenarios/static-1200-right.toml")).unwrap();
    let world = World::new(&s, &RobotConfig::default());
    let nan = RobotTruth {
        pose: Pose2 {
            x_mm: f64::NAN,
            y_mm: f64::NAN,
            theta_rad: f64::NAN,
        },
        joint_rad: [f64::NAN; 2],
        gripper_rad: [f64::NAN; 3],
    };
    let t = world.truth(&nan, 0, 0, [0.0; 2]);
    assert_eq!(
        t.robot_pose,
        [
            s.robot_start.x_mm,
            s.robot_start.y_mm,
            s.robot_start.theta_rad
        ]
    );
    assert_eq!(t.joint_rad, s.arm_start_rad);
    assert_eq!(t.target_world_mm, s.target.start_mm);
}

/// Cost of one world step plus its truth message (run with `--ignored --nocapture` in
/// release): the simulator steps the world at ≥ 100 Hz, so anything under a microsecond is
/// noise next to the body physics.
#[test]
#[ignore = "a measurement, not a check"]
fn step_cost() {
    let s = load_scenario(config_dir().join("scenarios/circle-1500.toml")).unwrap();
    let mut world = World::new(&s, &RobotConfig::default());
    let mut r = reaching(Pose2::default(), 400.0, -100.0, 0.0, 0.0, OPEN);
    let n = 1_000_000u32;
    let start = std::time::Instant::now();
    let mut acc = 0.0;
    for k in 0..n {
        let t = k as f64 * 1e-3;
        r.pose.x_mm = t;
        world.step(t, &r);
        acc += world
            .truth(&r, k as u64, k as u64, [0.0; 2])
            .target_world_mm[0];
    }
    let ns = start.elapsed().as_nanos() as f64 / n as f64;
    eprintln!("World::step + truth: {ns:.0} ns ({acc:.0})");
}
