"""A ROS 2-over-Zenoh subscriber to every topic of a domain, for scripts/bench-ros: it counts
samples and bytes per key until SIGTERM, then prints one JSON line. (Subscribing matters: with
no subscriber, the router would drop the mirror's puts without forwarding them.)

Usage: python3 ros_live_sink.py ENDPOINT DOMAIN
"""

import json
import signal
import sys
import threading
from collections import Counter

import zenoh


def main(endpoint, domain):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    lock = threading.Lock()
    samples, size = Counter(), Counter()

    def on(s):
        topic = "/".join(str(s.key_expr).split("/")[1:-2])
        with lock:
            samples[topic] += 1
            size[topic] += len(s.payload.to_bytes())

    sub = session.declare_subscriber(f"{domain}/**", on)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    print("sink: ready", flush=True)
    done.wait()
    sub.undeclare()
    session.close()
    with lock:
        print(json.dumps({"samples": sum(samples.values()), "bytes": sum(size.values()), "topics": len(samples)}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
