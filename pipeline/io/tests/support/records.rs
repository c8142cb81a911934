//! Record fixtures shared by the grasp-io tests.

use grasp_schema::GraspRecord;

/// Grasp row `i`: ten a scene, every third a success, every second scored.
pub fn grasp(i: u32) -> GraspRecord {
    GraspRecord {
        scene_id: format!("s{}", i / 10),
        grasp_index: i % 10,
        x_px: f64::from(i),
        y_px: f64::from(i) * 0.5,
        width_px: 40.0,
        jaw_px: 15.0,
        theta_rad: -1.0 + f64::from(i % 20) * 0.1,
        success: i.is_multiple_of(3),
        label_source: "dataset".into(),
        score: i.is_multiple_of(2).then_some(0.5),
        trial: None,
    }
}
