//! The observer as a user meets it: a Foxglove client watching a run live, the run's MCAP
//! recording read back channel by channel, and the PNG plots (drawn at the end of the run
//! and again by `skein plot` from the recording).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use foxglove::messages::PosesInFrame;
use foxglove::Decode;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use skein_protocol::{decode, WorldState};
use skein_tests::*;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// (topic -> (message encoding, schema name, messages)) of a recording, read with the mcap
/// crate directly (not through the observer's own reader).
fn channels(path: &Path) -> BTreeMap<String, (String, Option<String>, u64)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a finished MCAP has a summary");
    assert!(summary.stats.is_some(), "finished with statistics");
    let mut out = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.expect("every record reads back");
        let e = out.entry(m.channel.topic.clone()).or_insert((
            m.channel.message_encoding.clone(),
            m.channel.schema.as_ref().map(|s| s.name.clone()),
            0,
        ));
        e.2 += 1;
    }
    out
}

/// Raw payloads of one topic, in recording order.
fn payloads(path: &Path, topic: &str) -> Vec<Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == topic)
        .map(|m| m.data.into_owned())
        .collect()
}

/// A PNG that decodes, has the expected size, and shows something (many colours, not blank).
fn check_png(path: &Path, size: (u32, u32)) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), size, "{}", path.display());
    let px = info.color_type.samples();
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(px).collect();
    let colours: BTreeSet<&[u8]> = pixels.iter().copied().collect();
    let white = pixels
        .iter()
        .filter(|p| p.iter().take(3).all(|&c| c == 255))
        .count();
    assert!(
        colours.len() > 20,
        "{}: only {} colours",
        path.display(),
        colours.len()
    );
    let inked = 1.0 - white as f64 / pixels.len() as f64;
    assert!(
        inked > 0.005,
        "{}: {:.2}% of the image drawn",
        path.display(),
        inked * 100.0
    );
}

const PLOTS: [(&str, (u32, u32)); 4] = [
    ("formation_error.png", (1000, 560)),
    ("separation.png", (1000, 560)),
    ("trajectories_top.png", (860, 860)),
    ("trajectories_side.png", (860, 860)),
];

#[test]
fn recording_holds_every_channel_and_plots_come_back_from_it() {
    let _g = heavy();
    let dir = scratch("recording");
    // Through the fake Vicon: the world publishes mocap frames, the sensing service
    // measures; lock-step, so every message of every step is on the bus exactly once.
    let scenario = root().join("examples/pyramid/vicon.toml");
    let o = skein(
        &["run", scenario.to_str().unwrap(), "--out", dir.to_str().unwrap()],
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("recording.mcap"),
        "the run names its recording: {stdout}"
    );
    let summary = read_json(&dir.join("summary.json"));
    let steps = summary["steps"].as_u64().unwrap();
    let rec = dir.join("recording.mcap");
    let ch = channels(&rec);

    let p = "skein/v1/default";
    let mut expected = vec![
        format!("{p}/world/state"),
        format!("{p}/world/summary"),
        "/world/state".into(),
        "/world/summary".into(),
        "/mission".into(),
        "/events".into(),
        "/alive".into(),
        "/scene/vehicles".into(),
        "/scene/sensing_graph".into(),
        "/scene/commands".into(),
        "/scene/ghost".into(),
        "/tf".into(),
        "/poses".into(),
        format!("{p}/mocap/frame"),
        "/mocap/frame".into(),
        format!("{p}/sensing/status"),
        "/sensing/status".into(),
        format!("{p}/world/tick"),
        "/world/tick".into(),
        format!("{p}/sensing/tick"),
        "/sensing/tick".into(),
    ];
    for i in 0..5 {
        for leaf in ["sensing", "cmd_vel", "status"] {
            expected.push(format!("{p}/agent/{i}/{leaf}"));
            expected.push(format!("/agent/{i}/{leaf}"));
        }
    }
    let missing: Vec<&String> = expected.iter().filter(|t| !ch.contains_key(*t)).collect();
    assert!(
        missing.is_empty(),
        "missing channels {missing:?}; have {:?}",
        ch.keys()
    );

    // Schemas Foxglove knows: its well-known protobuf ones and JSON Schema.
    let schema = |t: &str| ch[t].1.clone().unwrap_or_default();
    assert_eq!(ch["/poses"].0, "protobuf");
    assert_eq!(schema("/poses"), "foxglove.PosesInFrame");
    assert_eq!(schema("/tf"), "foxglove.FrameTransforms");
    assert_eq!(schema("/scene/vehicles"), "foxglove.SceneUpdate");
    assert_eq!(schema("/events"), "foxglove.Log");
    assert_eq!(
        (ch["/world/state"].0.as_str(), schema("/world/state").as_str()),
        ("json", "skein.WorldState")
    );
    assert_eq!(ch[&format!("{p}/world/state")].0, "postcard");
    assert_eq!(
        (ch["/mocap/frame"].0.as_str(), schema("/mocap/frame").as_str()),
        ("json", "skein.MocapFrame")
    );
    // Every mocap frame the fake Vicon published is in the recording.
    let published = summary["mocap"]["frames_published"].as_u64().unwrap();
    assert_eq!(ch[&format!("{p}/mocap/frame")].2, published, "mocap frames");
    assert_eq!(ch["/mocap/frame"].2, published, "decoded mocap frames");

    // Nothing lost: the world publishes one state per step, and the recorder kept them all
    // (its queue never overflowed) or the bus dropped very few under load.
    let raw_states = payloads(&rec, &format!("{p}/world/state"));
    let n = raw_states.len() as u64;
    assert!(
        n <= steps && n * 100 >= steps * 98,
        "{n} states recorded of {steps} steps"
    );
    let observer_log = std::fs::read_to_string(dir.join("observer.log")).unwrap();
    assert!(observer_log.contains(" 0 dropped"), "{observer_log}");
    for i in 0..5 {
        let sensing = ch[&format!("{p}/agent/{i}/sensing")].2;
        assert!(
            sensing * 100 >= steps * 98,
            "agent {i}: {sensing} measurements for {steps} steps"
        );
    }
    // Raw means exact: the last recorded state is where the summary says the vehicles landed.
    let last: WorldState = decode(raw_states.last().unwrap()).unwrap();
    let landed: Vec<[f64; 3]> = serde_json::from_value(summary["landed_positions"].clone()).unwrap();
    let got: Vec<[f64; 3]> = last.vehicles.iter().map(|v| v.pos).collect();
    assert_eq!(got, landed, "bit for bit");

    // Plots drawn at the end of the run.
    let plots = dir.join("plots");
    let mut first = Vec::new();
    for (name, size) in PLOTS {
        check_png(&plots.join(name), size);
        first.push(std::fs::read(plots.join(name)).unwrap());
    }
    // `skein plot` draws them again from the recording alone, identically.
    std::fs::remove_dir_all(&plots).unwrap();
    let o = skein(&["plot", dir.to_str().unwrap()], Duration::from_secs(60));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for ((name, size), before) in PLOTS.iter().zip(&first) {
        check_png(&plots.join(name), *size);
        assert!(
            std::fs::read(plots.join(name)).unwrap() == *before,
            "{name} differs"
        );
    }
    // A directory without a recording: one line, non-zero exit, no panic.
    let empty = scratch("recording-none");
    let o = skein(&["plot", empty.to_str().unwrap()], Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("recording.mcap") && err.lines().count() == 1,
        "{err}"
    );
}

/// Read text frames until `pred` picks one out (or the deadline passes).
async fn next_json<S>(ws: &mut S, deadline: Instant, pred: impl Fn(&Value) -> bool) -> Value
where
    S: StreamExt<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = tokio::time::timeout(left, ws.next())
            .await
            .expect("server message before the deadline")
            .expect("connection open")
            .expect("valid frame");
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(&t).unwrap();
            if pred(&v) {
                return v;
            }
        }
    }
}

#[test]
fn foxglove_client_sees_the_swarm_live() {
    let _g = heavy();
    let dir = scratch("live");
    let port = free_port();
    let scenario = root().join("examples/pyramid/demo.toml");
    let mut child = Command::new(bin("skein"))
        .args([
            "run",
            scenario.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--live",
            "--live-port",
            &port.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let poses = rt.block_on(async {
        let deadline = Instant::now() + Duration::from_secs(60);
        let url = format!("ws://127.0.0.1:{port}");
        // The observer starts with the run; retry while nothing listens yet. The client
        // offers the subprotocols the Foxglove app offers; the server picks the SDK's.
        let mut ws = loop {
            let mut req = url.as_str().into_client_request().unwrap();
            req.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                "foxglove.sdk.v1, foxglove.websocket.v1".parse().unwrap(),
            );
            match tokio_tungstenite::connect_async(req).await {
                Ok((ws, resp)) => {
                    let proto = resp.headers().get("Sec-WebSocket-Protocol").unwrap();
                    assert_eq!(proto, "foxglove.sdk.v1");
                    break ws;
                }
                Err(tokio_tungstenite::tungstenite::Error::Io(e))
                    if e.kind() == std::io::ErrorKind::ConnectionRefused && Instant::now() < deadline =>
                {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(e) => panic!("cannot connect to {url}: {e}"),
            }
        };
        next_json(&mut ws, deadline, |v| v["op"] == "serverInfo").await;
        let ad = next_json(&mut ws, deadline, |v| {
            v["op"] == "advertise"
                && v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|c| c["topic"] == "/poses")
        })
        .await;
        let channel = ad["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == "/poses")
            .unwrap();
        assert_eq!(channel["schemaName"], "foxglove.PosesInFrame");
        assert_eq!(channel["encoding"], "protobuf");
        let sub = json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]});
        ws.send(Message::Text(sub.to_string().into())).await.unwrap();
        // Binary message data: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
        let mut poses = Vec::new();
        while poses.len() < 20 {
            let left = deadline.saturating_duration_since(Instant::now());
            let msg = tokio::time::timeout(left, ws.next())
                .await
                .expect("poses before the deadline");
            if let Some(Ok(Message::Binary(b))) = msg {
                if b[0] == 1 && u32::from_le_bytes(b[1..5].try_into().unwrap()) == 7 {
                    poses.push(PosesInFrame::decode(&b[13..]).expect("a PosesInFrame"));
                }
            }
        }
        poses
    });
    for p in &poses {
        assert_eq!(p.frame_id, "world");
        assert_eq!(p.poses.len(), 5, "one pose per vehicle");
        for q in &p.poses {
            let pos = q.position.unwrap();
            assert!(pos.x.is_finite() && pos.y.is_finite() && (0.0..3.0).contains(&pos.z));
        }
    }
    // The swarm moves while we watch (taking off, then forming).
    assert_ne!(
        poses.first().unwrap().poses,
        poses.last().unwrap().poses,
        "poses change over time"
    );

    // Land it (Ctrl-C): the operator command is recorded too.
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    assert!(
        wait_until(Duration::from_secs(60), || child.try_wait().unwrap().is_some()),
        "skein did not exit"
    );
    assert!(child.wait().unwrap().success());
    let ch = channels(&dir.join("recording.mcap"));
    for t in ["/operator", "skein/v1/default/operator", "/poses", "/scene/ghost"] {
        assert!(ch.contains_key(t), "{t} missing: {:?}", ch.keys());
    }
}
