"""An independent ROS 2-over-Zenoh peer for the live mirror `skein-ros` (tests/tests/ros_mirror.rs).

Usage: python3 ros_live_oracle.py ENDPOINT DOMAIN SENT_JSONL

Written from rmw_zenoh's design document (ros2/rmw_zenoh, docs/design.md), not from the
mirror's code, with PyPI tooling only: `eclipse-zenoh` for the session and `rosbags` for CDR
and the RIHS01 type hashes (its own Jazzy definitions). It joins the ROS side's router at
ENDPOINT as a Zenoh client, as an rmw_zenoh peer would reach it, and:

1. discovers the mirror's node and publishers from the liveliness tokens under
   `@ros2_lv/DOMAIN/...` (NN and MP; `/` inside names mangled to `%`);
2. checks every data key it hears against a discovered publisher:
   `DOMAIN/<topic>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>`, the hash equal to the one
   rosbags computes for that type;
3. parses every attachment itself (i64 LE sequence number, i64 LE source timestamp in ns,
   a varint 16 and the 16-byte GID: 33 bytes), sequence numbers strictly increasing and one
   GID per publisher;
4. decodes payloads with rosbags and checks them against the Skein messages that were put on
   the swarm's bus (SENT_JSONL, one JSON object per line, written by the test);
5. the same for the plain-key mode (zenoh-bridge-ros2dds: `skein/vehicle_0/pose`, raw CDR,
   no attachment);
6. then the way back in: finds the mirror's subscribers (MS tokens, their types checked the
   same way) and publishes, rmw_zenoh style, one valid move, a truncated move, a NaN move,
   a move of the wrong type (a Twist), garbage on land and a valid e-stop; and, plain-key
   style, one valid land. The test checks what reached the swarm and the mirror's counters.

Prints one line per check and `live oracle: OK` at the end; exits non-zero on any failure.
"""

import json
import math
import os
import struct
import sys
import threading
import time
from collections import defaultdict

import zenoh
from rosbags.typesys import Stores, get_typestore

JAZZY = get_typestore(Stores.ROS2_JAZZY)
DEADLINE_S = 90.0
ENOUGH = 10  # samples of every topic before the values are checked


def fail(msg):
    print(f"live oracle: FAIL: {msg}", flush=True)
    os._exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def dds_name(ros_type):
    """geometry_msgs/msg/Twist -> geometry_msgs::msg::dds_::Twist_ (rmw_zenoh's key chunk)."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_of(dds):
    pkg, kind, dds_, name = dds.split("::")
    check(dds_ == "dds_" and name.endswith("_"), f"not a DDS-mangled type: {dds}")
    return f"{pkg}/{kind}/{name[:-1]}"


def parse_attachment(b):
    check(b is not None, "a put without an attachment (rmw_zenoh requires one)")
    check(len(b) == 33, f"attachment of {len(b)} bytes, want 33")
    seq, ts = struct.unpack_from("<qq", b, 0)
    check(b[16] == 16, f"GID length varint {b[16]}, want 16")
    return seq, ts, bytes(b[17:33])


class Graph:
    """Liveliness tokens by kind."""

    def __init__(self):
        self.lock = threading.Lock()
        self.tokens = set()

    def on(self, sample):
        k = str(sample.key_expr)
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.tokens.add(k)
            else:
                self.tokens.discard(k)

    def entities(self, domain):
        out = []
        with self.lock:
            toks = list(self.tokens)
        for t in toks:
            parts = t.split("/")
            check(parts[0] == "@ros2_lv" and parts[1] == str(domain), f"token {t}")
            kind = parts[5]
            if kind == "NN":
                check(len(parts) == 9, f"node token {t}")
                out.append({"kind": kind, "ns": parts[7], "node": parts[8], "zid": parts[2]})
            elif kind in ("MP", "MS"):
                check(len(parts) == 13, f"endpoint token has {len(parts)} chunks: {t}")
                out.append(
                    {
                        "kind": kind,
                        "node": parts[8],
                        "topic": parts[9].replace("%", "/"),
                        "type": parts[10],
                        "hash": parts[11],
                        "qos": parts[12],
                        "zid": parts[2],
                    }
                )
        return out


def main(endpoint, domain, sent_path):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    graph = Graph()
    lv = session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", graph.on, history=True)

    lock = threading.Lock()
    rmw = defaultdict(list)  # key -> [(payload, attachment)]
    plain = defaultdict(list)  # key -> [(payload, attachment)]

    def on_rmw(s):
        a = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            rmw[str(s.key_expr)].append((s.payload.to_bytes(), a))

    def on_plain(s):
        a = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            plain[str(s.key_expr)].append((s.payload.to_bytes(), a))

    subs = [
        session.declare_subscriber(f"{domain}/**", on_rmw),
        session.declare_subscriber("skein/**", on_plain),
        session.declare_subscriber("tf", on_plain),
        session.declare_subscriber("diagnostics", on_plain),
    ]

    # 1. Discovery: the node and its publishers, the lazily created ones included.
    want_pubs = {
        "/tf": "tf2_msgs/msg/TFMessage",
        "/skein/vehicle_0/pose": "geometry_msgs/msg/PoseStamped",
        "/skein/vehicle_1/pose": "geometry_msgs/msg/PoseStamped",
        "/skein/agent_0/cmd_vel": "geometry_msgs/msg/TwistStamped",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "/skein/formation": "visualization_msgs/msg/MarkerArray",
    }
    want_subs = {
        "/skein/land": "std_msgs/msg/Empty",
        "/skein/estop": "std_msgs/msg/Empty",
        "/skein/move": "geometry_msgs/msg/Vector3",
        "/skein/turn": "std_msgs/msg/Float64",
        "/skein/scale": "std_msgs/msg/Float64",
        "/skein/reshape": "std_msgs/msg/UInt32",
    }
    deadline = time.monotonic() + DEADLINE_S
    while True:
        ents = graph.entities(domain)
        pubs = {e["topic"]: e for e in ents if e["kind"] == "MP" and e["node"] == "skein_mirror"}
        msubs = {e["topic"]: e for e in ents if e["kind"] == "MS" and e["node"] == "skein_mirror"}
        nodes = [e for e in ents if e["kind"] == "NN" and e["node"] == "skein_mirror"]
        if nodes and all(t in pubs for t in want_pubs) and all(t in msubs for t in want_subs):
            break
        if time.monotonic() > deadline:
            fail(
                f"discovery: node {bool(nodes)}, publishers {sorted(pubs)}, subscribers {sorted(msubs)}"
            )
        time.sleep(0.05)
    for topic, ty in list(want_pubs.items()) + list(want_subs.items()):
        e = pubs.get(topic) or msubs[topic]
        check(e["type"] == dds_name(ty), f"{topic}: token type {e['type']}, want {dds_name(ty)}")
        check(
            e["hash"] == JAZZY.hash_rihs01(ty),
            f"{topic}: token hash {e['hash']}, rosbags says {JAZZY.hash_rihs01(ty)}",
        )
    print(f"discovered node skein_mirror: {len(pubs)} publishers, {len(msubs)} subscribers, types and RIHS01 hashes as rosbags computes them", flush=True)

    # 2-4. Data on rmw_zenoh keys.
    key_of = {
        f"{domain}/{t.lstrip('/')}/{e['type']}/{e['hash']}": (t, ros_type_of(e["type"]))
        for t, e in pubs.items()
    }
    plain_want = ["skein/vehicle_0/pose", "skein/agent_0/cmd_vel", "tf", "diagnostics", "skein/formation"]
    while True:
        with lock:
            counts = {k: len(rmw.get(k, [])) for k in key_of}
            pcounts = {k: len(plain.get(k, [])) for k in plain_want}
        if all(c >= ENOUGH for c in counts.values()) and all(c >= ENOUGH for c in pcounts.values()):
            break
        if time.monotonic() > deadline:
            fail(f"too few samples: rmw {counts}, plain {pcounts}")
        time.sleep(0.05)
    with lock:
        rmw_snap = {k: list(v) for k, v in rmw.items()}
        plain_snap = {k: list(v) for k, v in plain.items()}

    sent = defaultdict(list)
    with open(sent_path) as f:
        for line in f:
            try:
                m = json.loads(line)
            except json.JSONDecodeError:
                continue  # the line being written
            sent[m["kind"]].append(m["msg"])
    poses = defaultdict(set)  # vehicle id -> {(x, y, z)}
    yaws = {}
    for ws in sent["world"]:
        for v in ws["vehicles"]:
            poses[v["id"]].add(tuple(v["pos"]))
            yaws[(v["id"], tuple(v["pos"]))] = v["yaw"]
    cmds = defaultdict(set)
    for c in sent["cmd"]:
        cmds[c["agent"]].add(tuple(c["vel"]))
    statuses = {(s["agent"], s["answered"]): s for s in sent["status"]}
    check(poses and cmds and statuses, "the test sent nothing")

    now_ns = time.time_ns()
    gids = {}
    for key, samples in rmw_snap.items():
        if key.startswith(f"{domain}/skein/") and key.split("/")[2] in ("land", "estop", "move", "turn", "scale", "reshape"):
            continue  # the way back in, ours
        check(key in key_of, f"data on {key}, which no discovered publisher announced")
        topic, ty = key_of[key]
        last_seq = None
        for payload, att in samples:
            seq, ts, gid = parse_attachment(att)
            check(last_seq is None or seq > last_seq, f"{topic}: sequence {seq} after {last_seq}")
            last_seq = seq
            check(abs(ts - now_ns) < 600e9, f"{topic}: source timestamp {ts} is not now")
            check(gids.setdefault(key, gid) == gid, f"{topic}: the GID changed")
            check_value(topic, ty, payload, poses, yaws, cmds, statuses)
    check(len(set(gids.values())) == len(gids), "two publishers share a GID")
    print(f"rmw_zenoh data: {sum(len(v) for v in rmw_snap.values())} samples on {len(gids)} keys, 33-byte attachments, values match what was sent", flush=True)
    for what in ("/tf", "pose", "cmd_vel", "/diagnostics", "/skein/formation"):
        print(f"  {what} match", flush=True)

    # 5. Plain keys (zenoh-bridge-ros2dds).
    plain_types = {
        "tf": "tf2_msgs/msg/TFMessage",
        "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "skein/formation": "visualization_msgs/msg/MarkerArray",
    }
    n = 0
    for key, samples in plain_snap.items():
        if key.startswith("skein/vehicle_"):
            ty = "geometry_msgs/msg/PoseStamped"
        elif key.startswith("skein/agent_"):
            ty = "geometry_msgs/msg/TwistStamped"
        elif key in plain_types:
            ty = plain_types[key]
        else:
            continue  # the way back in
        for payload, att in samples:
            check(att is None, f"plain key {key} carries an attachment")
            check_value("/" + key, ty, payload, poses, yaws, cmds, statuses)
            n += 1
    print(f"plain keys (bridge-ros2dds): {n} samples, raw CDR, no attachment, values match", flush=True)

    # 6. The way back in.
    gid = os.urandom(16)
    seqs = defaultdict(int)

    def put_rmw(topic, ty, payload):
        seqs[topic] += 1
        att = struct.pack("<qq", seqs[topic], time.time_ns()) + bytes([16]) + gid
        key = f"{domain}/{topic.lstrip('/')}/{dds_name(ty)}/{JAZZY.hash_rihs01(ty)}"
        session.put(key, payload, attachment=att)

    V3 = JAZZY.types["geometry_msgs/msg/Vector3"]
    Empty = JAZZY.types["std_msgs/msg/Empty"]
    Twist = JAZZY.types["geometry_msgs/msg/Twist"]
    ser = JAZZY.serialize_cdr
    good_move = bytes(ser(V3(x=0.5, y=-0.25, z=0.0), "geometry_msgs/msg/Vector3"))
    put_rmw("/skein/move", "geometry_msgs/msg/Vector3", good_move)
    put_rmw("/skein/move", "geometry_msgs/msg/Vector3", good_move[:20])  # truncated
    put_rmw("/skein/move", "geometry_msgs/msg/Vector3", bytes(ser(V3(x=math.nan, y=0.0, z=0.0), "geometry_msgs/msg/Vector3")))
    twist = Twist(linear=V3(x=1.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0))
    put_rmw("/skein/move", "geometry_msgs/msg/Twist", bytes(ser(twist, "geometry_msgs/msg/Twist")))  # wrong type
    put_rmw("/skein/land", "std_msgs/msg/Empty", b"\x07\x07\x00\x00garbage")  # not CDR
    put_rmw("/skein/estop", "std_msgs/msg/Empty", bytes(ser(Empty(), "std_msgs/msg/Empty")))
    session.put("skein/land", bytes(ser(Empty(), "std_msgs/msg/Empty")))  # plain key
    print("way back in: sent 1 good move, 1 truncated, 1 NaN, 1 of the wrong type, garbage on land, 1 e-stop; plain: 1 land", flush=True)
    time.sleep(0.2)  # let the puts leave before the session closes (the test waits on their effects)
    for s in subs:
        s.undeclare()
    lv.undeclare()
    session.close()
    print("live oracle: OK", flush=True)


def stamp_ok(h):
    return h.stamp.sec > 1_600_000_000 and 0 <= h.stamp.nanosec < 1_000_000_000


def check_value(topic, ty, payload, poses, yaws, cmds, statuses):
    check(payload[:4] == b"\x00\x01\x00\x00", f"{topic}: CDR header {payload[:4]!r}")
    m = JAZZY.deserialize_cdr(payload, ty)
    # rosbags' deserializer reads exactly the message; re-serialising must give the same bytes.
    check(bytes(JAZZY.serialize_cdr(m, ty)) == bytes(payload), f"{topic}: bytes do not round-trip through rosbags")
    if ty == "tf2_msgs/msg/TFMessage":
        check(m.transforms, f"{topic}: empty")
        for t in m.transforms:
            check(t.header.frame_id == "world" and stamp_ok(t.header), f"{topic}: header {t.header}")
            vid = int(t.child_frame_id.removeprefix("vehicle_"))
            p = (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z)
            check(p in poses[vid], f"{topic}: vehicle {vid} at {p}, never sent")
            check_yaw(topic, t.transform.rotation, yaws[(vid, p)])
    elif ty == "geometry_msgs/msg/PoseStamped":
        vid = int(topic.split("/")[2].removeprefix("vehicle_"))
        check(m.header.frame_id == "world" and stamp_ok(m.header), f"{topic}: header {m.header}")
        p = (m.pose.position.x, m.pose.position.y, m.pose.position.z)
        check(p in poses[vid], f"{topic}: {p} never sent")
        check_yaw(topic, m.pose.orientation, yaws[(vid, p)])
    elif ty == "geometry_msgs/msg/TwistStamped":
        aid = int(topic.split("/")[2].removeprefix("agent_"))
        check(m.header.frame_id == f"vehicle_{aid}" and stamp_ok(m.header), f"{topic}: header {m.header}")
        v = (m.twist.linear.x, m.twist.linear.y, m.twist.linear.z)
        check(v in cmds[aid], f"{topic}: {v} never sent")
        check((m.twist.angular.x, m.twist.angular.y, m.twist.angular.z) == (0.0, 0.0, 0.0), f"{topic}: angular")
    elif ty == "diagnostic_msgs/msg/DiagnosticArray":
        check(len(m.status) == 1, f"{topic}: {len(m.status)} statuses")
        st = m.status[0]
        aid = int(st.name.removeprefix("skein/agent_"))
        kv = {x.key: json.loads(x.value) for x in st.values}
        sent = statuses.get((aid, kv.get("answered")))
        check(sent is not None, f"{topic}: status {kv} never sent")
        check(kv == sent, f"{topic}: {kv} != sent {sent}")
        check(st.level == (1 if sent["gridlocked"] else 0) and st.hardware_id == f"vehicle_{aid}", f"{topic}: level/hardware_id")
    elif ty == "visualization_msgs/msg/MarkerArray":
        check(len(m.markers) == 2, f"{topic}: {len(m.markers)} markers")
        mk = m.markers[0]
        check(mk.ns == "skein/vehicles" and mk.type == 7 and mk.header.frame_id == "world", f"{topic}: {mk.ns} {mk.type}")
        for p in mk.points:
            check(any((p.x, p.y, p.z) in s for s in poses.values()), f"{topic}: sphere at {p} is no vehicle")
    else:
        fail(f"{topic}: unexpected type {ty}")


def check_yaw(topic, q, yaw):
    got = 2.0 * math.atan2(q.z, q.w)
    d = abs((got - yaw + math.pi) % (2 * math.pi) - math.pi)
    check(d < 1e-9 and q.x == 0.0 and q.y == 0.0, f"{topic}: yaw {got} != {yaw}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        fail("usage: ros_live_oracle.py ENDPOINT DOMAIN SENT_JSONL")
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
