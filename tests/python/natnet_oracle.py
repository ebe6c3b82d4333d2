"""Independent NatNet decoder for Skein's tests: PyPI `natnet` (0.3.0, pure Python, its own
parser of Motive's wire format) reads datagrams that the Rust `natnet` crate encoded, which
is what the fake Motive sends and what `skein-natnet` decodes.

Usage: natnet_oracle.py DATAGRAMS.hex MAJOR.MINOR
DATAGRAMS.hex holds one datagram per line, in hex. Prints one JSON object per datagram:
  {"kind": "frame", "frame": N, "bodies": [[id, [x, y, z], [qx, qy, qz, qw], valid, err], ...],
   "timestamp": s, "mid_exposure": t, "received": t, "transmit": t, "param": p}
  {"kind": "modeldef", "bodies": [[id, name, parent], ...]}
Each object also has "consumed": how many payload bytes the decoder read, and "size":
how many there are (PyPI natnet stops before the frame's end-of-data marker, and before
NatNet 4.1's precision timestamps, which it does not know). Fails (exit 1) on a datagram it
cannot decode at all.
"""

import json
import struct
import sys

from natnet import DataDescriptions, DataFrame, Version
from natnet.packet_buffer import PacketBuffer

NAT_MODELDEF = 5
NAT_FRAMEOFDATA = 7


def main() -> int:
    path, version = sys.argv[1], sys.argv[2]
    major, minor = (int(x) for x in version.split("."))
    v = Version(major, minor)
    with open(path) as f:
        lines = [l.strip() for l in f if l.strip()]
    for n, line in enumerate(lines):
        data = bytes.fromhex(line)
        msg_id, size = struct.unpack_from("<HH", data)
        if size != len(data) - 4:
            print(f"datagram {n}: header says {size} payload bytes, has {len(data) - 4}", file=sys.stderr)
            return 1
        buf = PacketBuffer(data[4:])
        if msg_id == NAT_FRAMEOFDATA:
            fr = DataFrame.read_from_buffer(buf, v)
            out = {
                "kind": "frame",
                "frame": fr.prefix.frame_number,
                "bodies": [
                    [b.id_num, list(b.pos), list(b.rot), b.tracking_valid, b.marker_error]
                    for b in fr.rigid_bodies
                ],
                "timestamp": fr.suffix.timestamp,
                "mid_exposure": fr.suffix.stamp_camera_mid_exposure,
                "received": fr.suffix.stamp_data_received,
                "transmit": fr.suffix.stamp_transmit,
                "param": fr.suffix.param,
            }
        elif msg_id == NAT_MODELDEF:
            d = DataDescriptions.read_from_buffer(buf, v)
            out = {
                "kind": "modeldef",
                "bodies": [[b.id_num, b.name, b.parent_id] for b in d.rigid_bodies],
            }
        else:
            print(f"datagram {n}: message id {msg_id} is not one this oracle checks", file=sys.stderr)
            return 1
        out["consumed"] = buf.pointer
        out["size"] = size
        print(json.dumps(out))
    print(f"natnet oracle: OK, {len(lines)} datagrams", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
