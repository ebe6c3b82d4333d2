//! A recording a ROS user can replay: the pyramid flown lock-step, then its ROS 2 channels
//! (in `recording.mcap`) and its ROS 2 bag (`ros2/`) read by independent ROS tooling from
//! PyPI (`rosbags`, `mcap-ros2-support`; scripts/test installs them), which checks every ROS
//! message against the raw/JSON channels of the same run (tests/python/ros_oracle.py).
//!
//! Without python3 or those modules this test fails and says so: scripts/test installs them, and a check
//! that passes because its oracle is missing would prove nothing.

use std::process::Command;
use std::time::Duration;

use skein_tests::*;

#[test]
fn ros_tooling_reads_every_ros_channel_as_the_raw_ones_say() {
    require_python(
        "rosbags, mcap, mcap_ros2",
        "rosbags==0.11.9 mcap==1.6.0 mcap-ros2-support==0.6.0",
    );
    let _g = heavy();
    let dir = scratch("ros-bag");
    let scenario = root().join("examples/pyramid/lockstep.toml");
    let o = skein(
        &["run", scenario.to_str().unwrap(), "--out", dir.to_str().unwrap()],
        Duration::from_secs(300),
    );
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        dir.join("ros2/metadata.yaml").is_file(),
        "the run wrote a ROS 2 bag"
    );

    let script = root().join("tests/python/ros_oracle.py");
    let out = run_with_deadline(
        Command::new("python3").arg(&script).arg(&dir),
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "the ROS oracle refused the run:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("ros oracle: OK"), "{stdout}");
    // The oracle saw every kind of ROS channel, not a subset that happened to decode.
    for what in [
        "/tf matches",
        "pose match",
        "cmd_vel match",
        "/diagnostics matches",
        "markers:",
        "ros2/ bag",
    ] {
        assert!(stdout.contains(what), "oracle did not check {what}:\n{stdout}");
    }
}
