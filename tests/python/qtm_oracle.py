"""Independent QTM RT client for Skein's tests: Qualisys' own Python SDK (`qtm-rt` 3.1.0,
its own implementation of the RT protocol) connects to a server (Skein's fake QTM), asks
for the 6D parameters and streams 6D frames, exactly as a QTM user's script would.

Usage: qtm_oracle.py HOST PORT FRAMES
Prints JSON lines: {"kind": "qtm_version", "text": ...}, {"kind": "names", "names": [...]}
(the 6D bodies' names, read with Python's own XML parser), then FRAMES of
{"kind": "frame", "frame": N, "timestamp": us, "bodies": [[[x, y, z], [r0..r8]], ...]}
with NaN as null. Exits 1 if it cannot connect or a step fails.
"""

import asyncio
import json
import math
import sys
import xml.etree.ElementTree as ET

import qtm_rt


def clean(v):
    return [None if math.isnan(x) else x for x in v]


async def main() -> int:
    host, port, want = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    conn = await qtm_rt.connect(host, port=port, version="1.25", timeout=5)
    if conn is None:
        print("qtm oracle: could not connect", file=sys.stderr)
        return 1
    v = await conn.qtm_version()
    print(json.dumps({"kind": "qtm_version", "text": v.decode()}))
    xml = await conn.get_parameters(parameters=["6d"])
    root = ET.fromstring(xml)
    names = [b.find("Name").text for b in root.find("The_6D").findall("Body")]
    print(json.dumps({"kind": "names", "names": names}))
    got = []
    done = asyncio.get_running_loop().create_future()

    def on_packet(p):
        header, bodies = p.get_6d()
        got.append(
            {
                "kind": "frame",
                "frame": p.framenumber,
                "timestamp": p.timestamp,
                "count": header.body_count,
                "bodies": [[clean(list(pos)), clean(list(rot.matrix))] for pos, rot in bodies],
            }
        )
        if len(got) >= want and not done.done():
            done.set_result(None)

    await conn.stream_frames(frames="allframes", components=["6d"], on_packet=on_packet)
    await asyncio.wait_for(done, timeout=30)
    await conn.stream_frames_stop()
    for g in got[:want]:
        print(json.dumps(g))
    conn.disconnect()
    print(f"qtm oracle: OK, {want} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
