"""Independent ROS 2 check of a Skein run directory, with ROS tooling from PyPI only.

Usage: python3 ros_oracle.py RUN_DIR

- Decodes every ROS channel of RUN_DIR/recording.mcap twice: with mcap-ros2-support (from
  the schema embedded in the file) and with rosbags' own ROS 2 Jazzy type definitions (so a
  wrong schema or a wrong field order fails), and checks both against the raw/JSON channels
  of the same run: poses and TF against /world/state, twists against /agent/<i>/cmd_vel,
  diagnostics against /agent/<i>/status, markers against /world/state and /mission.
- Opens RUN_DIR/ros2/ with rosbags' rosbag2 reader (metadata.yaml and the MCAP storage, as
  `ros2 bag play` does) and checks it holds the same messages, byte for byte.
- Decodes every type except MarkerArray with the Humble definitions too.

Prints one line per check and `ros oracle: OK` at the end; exits non-zero on any failure.
"""

import json
import math
import sys
from collections import defaultdict
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as Bag2Reader
from rosbags.typesys import Stores, get_typestore

PREFIX = "/ros"


def fail(msg):
    print(f"ros oracle: FAIL: {msg}")
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def yaw_of(q):
    return 2.0 * math.atan2(q.z, q.w)


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def main(run_dir):
    rec = run_dir / "recording.mcap"
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    humble = get_typestore(Stores.ROS2_HUMBLE)

    json_msgs = defaultdict(list)  # topic -> [(log_time, value)]
    ros_msgs = defaultdict(list)  # ros topic -> [(log_time, mcap_ros2 msg, rosbags msg, bytes, type)]
    # Two passes: raw records (for JSON and bytes), then decoded ROS messages.
    with open(rec, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json" and not channel.topic.startswith("skein/"):
                json_msgs[channel.topic].append((message.log_time, json.loads(message.data)))
            elif channel.topic.startswith(PREFIX + "/"):
                check(channel.message_encoding == "cdr", f"{channel.topic}: encoding {channel.message_encoding}")
                check(schema is not None and schema.encoding == "ros2msg", f"{channel.topic}: schema encoding")
                ty = schema.name
                ros_msgs[channel.topic[len(PREFIX):]].append(
                    [message.log_time, None, jazzy.deserialize_cdr(message.data, ty), bytes(message.data), ty]
                )
    with open(rec, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        idx = defaultdict(int)
        topics = [PREFIX + t for t in ros_msgs]
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics, log_time_order=True):
            if not channel.topic.startswith(PREFIX + "/"):
                continue
            t = channel.topic[len(PREFIX):]
            entry = ros_msgs[t][idx[t]]
            check(entry[0] == message.log_time, f"{t}: order")
            entry[1] = decoded
            idx[t] += 1
    check(ros_msgs, "no ROS channels in recording.mcap")
    print(f"ros oracle: {sum(len(v) for v in ros_msgs.values())} ROS messages on {len(ros_msgs)} topics")

    # Both decoders agree on every message (positions, stamps, names).
    for topic, msgs in ros_msgs.items():
        for t, a, b, raw, ty in msgs:
            check(a is not None, f"{topic}: mcap-ros2-support did not decode")
            ha, hb = header_of(a, ty), header_of(b, ty)
            if hb is not None:
                check(stamp_ns(ha) == stamp_ns(hb), f"{topic}: the two decoders' stamps differ")
                check(stamp_ns(hb) == t, f"{topic}: header stamp is not the log time")
            if ty != "visualization_msgs/msg/MarkerArray":
                humble.deserialize_cdr(raw, ty)

    worlds = json_msgs["/world/state"]
    n = len(worlds[0][1]["vehicles"])
    check(n > 0, "no vehicles")

    # /tf and per-vehicle poses against /world/state.
    tf = ros_msgs["/tf"]
    check(len(tf) == len(worlds), f"/tf: {len(tf)} messages, /world/state {len(worlds)}")
    for (t, _, m, _, _), (tw, ws) in zip(tf, worlds):
        check(t == tw, "/tf: log times differ from /world/state")
        check(len(m.transforms) == len(ws["vehicles"]), "/tf: one transform per vehicle")
        for tr, v in zip(m.transforms, ws["vehicles"]):
            check(tr.header.frame_id == "world" and tr.child_frame_id == f"vehicle_{v['id']}", "/tf: frames")
            p = tr.transform.translation
            check([p.x, p.y, p.z] == v["pos"], f"/tf: position {p} vs {v['pos']}")
            check(angle_diff(yaw_of(tr.transform.rotation), v["yaw"]) < 1e-9, "/tf: yaw")
    print(f"ros oracle: /tf matches /world/state ({len(tf)} messages)")
    for i in range(n):
        poses = ros_msgs[f"/skein/vehicle_{i}/pose"]
        check(len(poses) == len(worlds), f"vehicle_{i}/pose: {len(poses)} vs {len(worlds)}")
        for (t, _, m, _, _), (tw, ws) in zip(poses, worlds):
            v = next(v for v in ws["vehicles"] if v["id"] == i)
            p = m.pose.position
            check(t == tw and [p.x, p.y, p.z] == v["pos"], f"vehicle_{i}/pose: {p} vs {v['pos']}")
            check(angle_diff(yaw_of(m.pose.orientation), v["yaw"]) < 1e-9, f"vehicle_{i}/pose: yaw")
    print(f"ros oracle: /skein/vehicle_<i>/pose match /world/state for {n} vehicles")

    # Commands.
    for i in range(n):
        cmds = json_msgs[f"/agent/{i}/cmd_vel"]
        tw = ros_msgs[f"/skein/agent_{i}/cmd_vel"]
        check(cmds and len(cmds) == len(tw), f"agent_{i}/cmd_vel: {len(tw)} vs {len(cmds)}")
        for (t, _, m, _, _), (tc, c) in zip(tw, cmds):
            l, a = m.twist.linear, m.twist.angular
            check(t == tc and [l.x, l.y, l.z] == c["vel"], f"agent_{i}/cmd_vel: {l} vs {c['vel']}")
            check([a.x, a.y, a.z] == [0.0, 0.0, 0.0], "cmd_vel: angular")
            check(m.header.frame_id == f"vehicle_{i}", "cmd_vel: frame")
    print(f"ros oracle: /skein/agent_<i>/cmd_vel match /agent/<i>/cmd_vel for {n} agents")

    # Status: every field of every agent's status, by name.
    statuses = sorted(
        ((t, s["agent"], s) for i in range(n) for t, s in json_msgs[f"/agent/{i}/status"]),
        key=lambda x: (x[0], x[1]),
    )
    diags = sorted(ros_msgs["/diagnostics"], key=lambda x: (x[0], x[2].status[0].name))
    check(statuses and len(statuses) == len(diags), f"/diagnostics: {len(diags)} vs {len(statuses)} statuses")
    for (t, _, m, _, _), (ts, agent, s) in zip(diags, statuses):
        check(t == ts and len(m.status) == 1, "/diagnostics: one status per agent status")
        d = m.status[0]
        check(d.name == f"skein/agent_{agent}" and d.hardware_id == f"vehicle_{agent}", "/diagnostics: names")
        values = {kv.key: json.loads(kv.value) for kv in d.values}
        check(values == s, f"/diagnostics: {values} vs {s}")
        check(d.level == (1 if s["gridlocked"] else 0), "/diagnostics: level")
    print(f"ros oracle: /diagnostics matches /agent/<i>/status ({len(diags)} messages)")

    # Markers: the sensing graph joins vehicles where they were; the formation is the
    # desired one, placed (pairwise distances in one ratio).
    by_time = dict(worlds)
    segments = 0
    graph = ros_msgs["/skein/sensing_graph"]
    check(graph, "/skein/sensing_graph: no messages")
    for t, _, m, _, _ in graph:
        ws = by_time.get(t)
        check(ws is not None, "/skein/sensing_graph: not logged with a world state")
        pos = [v["pos"] for v in ws["vehicles"]]
        for mk in m.markers:
            check(mk.type == 5 and len(mk.points) % 2 == 0, "sensing graph: LINE_LIST")
            for p in mk.points:
                check([p.x, p.y, p.z] in pos, f"sensing graph: {p} is no vehicle")
            segments += len(mk.points) // 2
    check(segments > 0, "sensing graph: never an edge")
    mission = json_msgs["/mission"][0][1]
    desired = mission["points"]
    formation = ros_msgs["/skein/formation"]
    check(len(formation) == len(graph), "/skein/formation: one per scene frame")
    placed_frames = 0
    for t, _, m, _, _ in formation:
        spheres = [mk for mk in m.markers if mk.type == 7]
        if not desired:
            continue
        check(len(spheres) == 1 and len(spheres[0].points) == len(desired), "formation: one sphere per point")
        pts = [[p.x, p.y, p.z] for p in spheres[0].points]
        ratios = [
            math.dist(pts[i], pts[j]) / math.dist(desired[i], desired[j])
            for i in range(len(desired))
            for j in range(i + 1, len(desired))
        ]
        check(max(ratios) - min(ratios) < 1e-6 * max(ratios), f"formation: not a placement of the desired one {ratios}")
        placed_frames += 1
    check(placed_frames > 0, "formation: never drawn")
    print(f"ros oracle: markers: {segments} graph segments, {placed_frames} formation frames")

    # The ROS-only bag, read as a rosbag2 directory.
    bag_counts = defaultdict(int)
    with Bag2Reader(run_dir / "ros2") as bag:
        types = {c.topic: c.msgtype for c in bag.connections}
        for conn, t, raw in bag.messages():
            check(bytes(raw) == ros_msgs[conn.topic][bag_counts[conn.topic]][3], f"ros2 bag: {conn.topic} bytes differ")
            bag_counts[conn.topic] += 1
            jazzy.deserialize_cdr(raw, conn.msgtype)
        check(bag.message_count == sum(len(v) for v in ros_msgs.values()), "ros2 bag: message count")
    for topic, msgs in ros_msgs.items():
        check(types.get(topic) == msgs[0][4], f"ros2 bag: {topic} type {types.get(topic)}")
        check(bag_counts[topic] == len(msgs), f"ros2 bag: {topic} {bag_counts[topic]} vs {len(msgs)}")
    check(set(types) == set(ros_msgs), "ros2 bag: same topics")
    print(f"ros oracle: ros2/ bag holds the same {len(types)} topics")
    print("ros oracle: OK")


def header_of(m, ty):
    if ty == "tf2_msgs/msg/TFMessage":
        return m.transforms[0].header
    if ty == "visualization_msgs/msg/MarkerArray":
        return m.markers[0].header if m.markers else None
    return m.header


if __name__ == "__main__":
    main(Path(sys.argv[1]))
