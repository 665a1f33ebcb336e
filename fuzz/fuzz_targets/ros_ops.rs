//! rosbridge's incoming operations as the ROS client takes them from the WebSocket: each text
//! frame parsed (`protocol::parse`), a publish read against the arm's interface
//! (`protocol::read`: PoseStamped, TF into the client's one tree, Kortex feedback, joint
//! states) and as a live object's pose (`read_tf`, `tf_children`, `pose_stamped`), a service
//! response read as the client reads whether it was done (`service_outcome`). The first byte
//! picks the interface preset; the frames are the rest, one a line. A pose read is finite and a
//! gripper reading is within 0 (open) to 1 (closed): the session steers by them.
#![no_main]
lams_fuzz::capped!();

use lams::arm::ros::RosConfig;
use lams::arm::ros::frames::TfTree;
use lams::arm::ros::protocol::{
    Incoming, parse, pose_stamped, read, read_tf, service_outcome, tf_children,
};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let presets = RosConfig::preset_names();
    let config = RosConfig {
        preset: presets[usize::from(pick) % presets.len()].to_string(),
        ..RosConfig::default()
    };
    let iface = config.interface().expect("every preset resolves");
    let mut tf = TfTree::default();
    // rosbridge sends text frames: bytes that are not UTF-8 never reach `parse`.
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    for frame in text.split('\n') {
        match parse(frame) {
            Ok(Incoming::Publish { topic, msg }) => {
                if let Ok(r) = read(&iface, &mut tf, &topic, &msg) {
                    if let Some(p) = &r.pose {
                        assert!(p.is_finite(), "a pose with a non-finite number: {p:?}");
                    }
                    if let Some(g) = r.gripper {
                        assert!((0.0..=1.0).contains(&g), "a gripper reading of {g}");
                    }
                }
                let mut objects = TfTree::default();
                let _ = read_tf(&mut objects, &topic, &msg);
                let _ = tf_children(&msg);
                if let Ok(p) = pose_stamped(&msg, &topic, &iface.pose.base_frame) {
                    assert!(
                        p.is_finite(),
                        "an object's pose with a non-finite number: {p:?}"
                    );
                }
                let _ = tf.lookup(&iface.pose.base_frame, &iface.pose.tool_frame);
            }
            Ok(Incoming::ServiceResponse { result, values, .. }) => {
                let _ = service_outcome(result, &values);
            }
            Ok(_) | Err(_) => {}
        }
    }
});
