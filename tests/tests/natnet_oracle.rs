//! The NatNet bytes the bridge relies on, read by an independent decoder: PyPI `natnet`
//! (0.3.0, its own pure-Python parser of Motive's format; scripts/test installs it) reads
//! the datagrams the fake Motive sends (the `natnet` crate's encoders, the same frames as
//! tests/tests/natnet_bridge.rs), and must find what the script put in and what the crate's
//! own decoder, the one `skein-natnet` uses, reads back: every rigid body's id, position,
//! quaternion, tracking flag and marker error, the frame number, the timestamps, and the
//! model definition's names. For NatNet 4.0 and 4.1.
//!
//! Where the two decoders part, the test says so instead of hiding it: PyPI natnet reads
//! neither the end-of-data marker nor NatNet 4.1's two precision-timestamp words (the
//! crate calls that layout spec-derived), so it stops 4 bytes (4.0) or 12 bytes (4.1)
//! before the end, and for 4.1 it takes the frame parameters from where the crate reads
//! the precision seconds. Those fields are left out of the comparison; Skein uses neither.
//!
//! Without python3 or the module the test fails with the reason; it never passes silently.

use std::fmt::Write as _;
use std::process::Command;
use std::time::Duration;

use skein_mocap::natnet::{FrameOfData, ModelDef, PlannedBody, SyntheticServer, Version};
use skein_tests::*;

const CLOCK_HZ: u64 = 10_000_000;
const FRAMES: u32 = 60;

fn model() -> ModelDef {
    skein_mocap::fake::model_for(&["cf1", "cf2", "obstacle_ß"].map(String::from))
}

/// A Motive position (Y up) and quaternion (x, y, z, w).
type Pose = ([f32; 3], [f32; 4]);

/// What frame `k` carries: ids and poses, `None` for a body that dropped out.
fn bodies(k: u32) -> Vec<(i32, Option<Pose>)> {
    let a = 0.013 * k as f32;
    vec![
        (
            1,
            Some((
                [0.5 + 0.001 * k as f32, 0.7, -0.25],
                [0.0, (a / 2.0).sin(), 0.0, (a / 2.0).cos()],
            )),
        ),
        (
            2,
            (k % 7 != 3).then_some(([-1.25e-3, 1.1, 1.0e3], [0.0, 0.0, 0.0, 1.0])),
        ),
        (3, Some(([f32::MIN_POSITIVE, -0.0, 3.5], [0.5, -0.5, 0.5, 0.5]))),
    ]
}

fn frame(k: u32) -> FrameOfData {
    let planned: Vec<PlannedBody> = bodies(k)
        .into_iter()
        .map(|(id, pose)| match pose {
            Some((p, q)) => PlannedBody::tracked(id, p, q),
            None => PlannedBody::dropout(id),
        })
        .collect();
    let mut f = SyntheticServer::new(Version::V4_1, CLOCK_HZ).frame(
        70_000 + k as i32,
        3.0 + f64::from(k) / 120.0,
        &planned,
    );
    f.timing.transmit = f.timing.camera_mid_exposure + 21_000 + u64::from(k);
    f
}

fn f32s(v: &serde_json::Value) -> Vec<f32> {
    // PyPI natnet unpacks f32s into Python floats, which print exactly; back to f32 is exact.
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn pypi_natnet_reads_the_fakes_datagrams_as_the_crate_and_the_script_say() {
    require_python("natnet", "natnet==0.3.0");
    let dir = scratch("natnet-oracle");
    for (version, name, unread) in [(Version::new(4, 0, 0, 0), "4.0", 4), (Version::V4_1, "4.1", 12)] {
        let mut datagrams = vec![model().to_datagram(version).unwrap()];
        datagrams.extend((0..FRAMES).map(|k| frame(k).to_datagram(version).unwrap()));
        let mut hex = String::new();
        for d in &datagrams {
            for b in d {
                write!(hex, "{b:02x}").unwrap();
            }
            hex.push('\n');
        }
        let path = dir.join(format!("natnet-{name}.hex"));
        std::fs::write(&path, hex).unwrap();
        let out = run_with_deadline(
            Command::new("python3")
                .arg(root().join("tests/python/natnet_oracle.py"))
                .arg(&path)
                .arg(name),
            Duration::from_secs(120),
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "NatNet {name}: PyPI natnet refused the datagrams:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let seen: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(
            seen.len(),
            datagrams.len(),
            "NatNet {name}: one answer per datagram"
        );

        // The model definition: every rigid body's id and name (UTF-8 included).
        let m = &seen[0];
        assert_eq!(m["kind"], "modeldef");
        assert_eq!(
            m["consumed"], m["size"],
            "NatNet {name}: the whole model definition is read"
        );
        let names: Vec<(i64, String)> = m["bodies"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| (b[0].as_i64().unwrap(), b[1].as_str().unwrap().to_owned()))
            .collect();
        assert_eq!(
            names,
            vec![(1, "cf1".into()), (2, "cf2".into()), (3, "obstacle_ß".into())],
            "NatNet {name}"
        );

        for (k, (d, py)) in datagrams[1..].iter().zip(&seen[1..]).enumerate() {
            let k = k as u32;
            let what = format!("NatNet {name}, frame {k}");
            let ours = FrameOfData::parse(d, version).unwrap();
            assert_eq!(py["kind"], "frame", "{what}");
            assert_eq!(
                py["consumed"].as_u64().unwrap() + unread,
                py["size"].as_u64().unwrap(),
                "{what}: PyPI natnet stops {unread} bytes before the end, where the formats part"
            );
            assert_eq!(
                py["frame"].as_i64().unwrap(),
                i64::from(ours.frame_number),
                "{what}"
            );
            assert_eq!(ours.frame_number, 70_000 + k as i32, "{what}");
            assert_eq!(
                py["timestamp"].as_f64().unwrap().to_bits(),
                ours.timing.timestamp.to_bits(),
                "{what}"
            );
            assert_eq!(
                py["mid_exposure"].as_u64().unwrap(),
                ours.timing.camera_mid_exposure,
                "{what}"
            );
            assert_eq!(
                py["received"].as_u64().unwrap(),
                ours.timing.camera_data_received,
                "{what}"
            );
            assert_eq!(py["transmit"].as_u64().unwrap(), ours.timing.transmit, "{what}");
            assert_eq!(
                ours.timing.transmit,
                ours.timing.camera_mid_exposure + 21_000 + u64::from(k),
                "{what}"
            );

            let py_bodies = py["bodies"].as_array().unwrap();
            let truth = bodies(k);
            assert_eq!(py_bodies.len(), truth.len(), "{what}");
            assert_eq!(ours.rigid_bodies.len(), truth.len(), "{what}");
            for ((pb, rb), (id, pose)) in py_bodies.iter().zip(&ours.rigid_bodies).zip(&truth) {
                let what = format!("{what}, body {id}");
                assert_eq!(pb[0].as_i64().unwrap(), i64::from(*id), "{what}");
                assert_eq!(rb.id, *id, "{what}");
                let (pos, quat) = (f32s(&pb[1]), f32s(&pb[2]));
                // Bit for bit, -0.0 and the smallest normal included.
                assert_eq!(bits(&pos), bits(&rb.position), "{what}: position");
                assert_eq!(bits(&quat), bits(&rb.orientation), "{what}: quaternion");
                assert_eq!(
                    pb[3].as_bool().unwrap(),
                    rb.tracking_valid(),
                    "{what}: tracking flag"
                );
                assert_eq!(
                    (pb[4].as_f64().unwrap() as f32).to_bits(),
                    rb.mean_marker_error.to_bits(),
                    "{what}"
                );
                match pose {
                    Some((p, q)) => {
                        assert!(rb.tracking_valid(), "{what}: tracked");
                        assert_eq!(bits(p), bits(&rb.position), "{what}: the script's position");
                        assert_eq!(bits(q), bits(&rb.orientation), "{what}: the script's quaternion");
                    }
                    None => assert!(!rb.tracking_valid(), "{what}: dropped out"),
                }
            }
        }
    }
}
