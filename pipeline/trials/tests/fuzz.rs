//! Bad input never panics (issue 15, part 7): the gripper reader ([`GripperGeometry::from_urdf`]:
//! a URDF and the STL collision meshes it names), given truncated, mutated or random bytes
//! (see `io/tests/support/fuzz.rs`), returns a geometry or an error naming the file, never
//! panics. Seeds: the plain Robotiq 2F-85 URDF of `shared/data/gripper/pick-place-robot` with
//! its collision meshes, and the reference's two-box `gripper.urdf` (`shared/anchors`).

#[path = "../../io/tests/support/fuzz.rs"]
mod fuzz_support;

use std::fs;
use std::path::Path;

use fuzz_support::Target;
use grasp_trials::gripper::GripperGeometry;

const ROBOTIQ: &str = "gripper/pick-place-robot";
const MESHES: &str = "meshes/robotiq_2f_85/collision";
const STLS: [&str; 5] = [
    "robotiq_85_base_link_coarse.STL",
    "inner_finger_coarse.STL",
    "inner_knuckle_coarse.STL",
    "outer_finger_coarse.STL",
    "outer_knuckle_coarse.STL",
];

fn sample(rel: &str) -> Option<Vec<u8>> {
    grasp_io::sample_data::find(rel).map(|p| fs::read(p).unwrap())
}

fn read(dir: &Path, file: &Path) -> Result<(), String> {
    // A fuzzed mesh is read through the Robotiq URDF, which names it.
    let urdf = if file.extension().is_some_and(|e| e == "urdf") {
        file.to_owned()
    } else {
        dir.join("urdf/robotiq_2f_85.urdf")
    };
    GripperGeometry::from_urdf(&urdf)
        .map(drop)
        .map_err(|e| e.to_string())
}

/// The Robotiq folder (`urdf/`, `meshes/…/collision/`) and the anchor gripper beside it; the
/// two URDFs and the two meshes the mapping reads (base link, inner finger) are fuzzed. An
/// error may name the URDF or a mesh it refers to (both in the folder).
fn gripper() -> Option<Target> {
    let mut t = Target::new("gripper urdf", read);
    for stl in &STLS[2..] {
        t = t.file(
            &format!("{MESHES}/{stl}"),
            &sample(&format!("{ROBOTIQ}/{MESHES}/{stl}"))?,
        );
    }
    for stl in &STLS[..2] {
        t = t.seed(
            &format!("{MESHES}/{stl}"),
            sample(&format!("{ROBOTIQ}/{MESHES}/{stl}"))?,
        );
    }
    let t = t
        .seed(
            "urdf/robotiq_2f_85.urdf",
            sample(&format!("{ROBOTIQ}/urdf/robotiq_2f_85.urdf"))?,
        )
        .seed("urdf/gripper.urdf", sample("../anchors/gripper.urdf")?);
    let dir = t.dir().display().to_string();
    Some(t.also(&[&dir]))
}

#[test]
fn fuzz_gripper() {
    if let Some(t) = gripper() {
        t.fuzz(256);
    }
}

/// Every seed reads as it is.
#[test]
fn seeds_read() {
    if let Some(t) = gripper() {
        t.seeds_read();
    }
}
