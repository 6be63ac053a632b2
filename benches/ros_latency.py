#!/usr/bin/env python3
"""Publish latency of `amg ros`'s grids, as a Cyclone DDS subscriber (PyPI `cyclonedds`)
receives them: the full /amg/costmap (and /amg/crowd_mean) and the /amg/costmap_updates
window after one answer, on SIDE×SIDE maps of 0.1 m cells. Latency = the time the sample
is taken by the subscriber − its header stamp (amg stamps a grid just before publishing;
both clocks are this machine's). Runs inside a private network namespace (DDS multicasts):

  unshare -n sh -c 'ip link set lo up && ip link set lo multicast on && exec "$@"' sh \
      python benches/ros_latency.py target/release/amg 1024 4096

Prints one line per size and message, and a JSON summary last.
"""
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "oracles"))
from ros_types import LATCHED, OccupancyGrid, OccupancyGridUpdate, Point, PointStamped, header, plain  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

amg, sizes = sys.argv[1], [int(s) for s in sys.argv[2:]]
latched, plain = LATCHED, plain()
dp = DomainParticipant(0)
cost_r = DataReader(dp, Topic(dp, "rt/amg/costmap", OccupancyGrid), qos=latched)
upd_r = DataReader(dp, Topic(dp, "rt/amg/costmap_updates", OccupancyGridUpdate), qos=plain)
crowd_w = DataWriter(dp, Topic(dp, "rt/amg/crowd", PointStamped), qos=plain)
summary = []


def stamp_of(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def samples(reader):
    """Valid samples only: a writer that left (the previous size's node) leaves an
    invalid sample (its instance disposed) behind."""
    return [s for s in reader.take(N=4) if hasattr(s, "header")]


def take(reader, seconds):
    end = time.time() + seconds
    while time.time() < end:
        got = samples(reader)
        if got:
            return got[0], time.time()
        time.sleep(0.002)
    return None, None


for side in sizes:
    d = tempfile.mkdtemp()
    with open(os.path.join(d, "m.pgm"), "wb") as f:
        f.write(b"P5 %d %d 255\n" % (side, side))
        row = bytes([0]) + bytes([254]) * (side - 2) + bytes([0])
        f.write(bytes([0]) * side + row * (side - 2) + bytes([0]) * side)
    with open(os.path.join(d, "m.yaml"), "w") as f:
        f.write("image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                "occupied_thresh: 0.65\nfree_thresh: 0.25\n")
    c = side * 0.05
    t0 = time.time() - 30
    with open(os.path.join(d, "j.csv"), "w") as f:
        f.write("x,y,label,t,yaw,layer,weight,image,raw\n")
        for i in range(12):
            f.write(f"{c - 9 + 1.5 * i},{c},{'crowd' if i % 3 == 0 else 'free'},{t0 + i},,,,,\n")
    proc = subprocess.Popen([amg, "ros", "--map", os.path.join(d, "m.yaml"), "--journal",
                             os.path.join(d, "j.csv")], stderr=subprocess.PIPE, text=True)
    try:
        g, at = take(cost_r, 300)
        if g is None:
            print(f"{side}: no cost map within 300 s"); continue
        full = at - stamp_of(g.header)
        mb = len(g.data) / 1e6
        print(f"{side}x{side}: /amg/costmap {mb:.1f} MB, {full * 1e3:.0f} ms", flush=True)
        time.sleep(1.5)
        h = header()
        crowd_w.write(PointStamped(header=h, point=Point(x=c + 2.0, y=c + 2.0, z=0.0)))
        # Both at once: the update comes first, the full grid within the publish period.
        u = g2 = upd = full2 = None
        end = time.time() + 120
        while time.time() < end and (u is None or g2 is None):
            for got in samples(upd_r):
                if u is None:
                    u, upd = got, time.time() - stamp_of(got.header)
            for got in samples(cost_r):
                if stamp_of(got.header) > stamp_of(g.header) and g2 is None:
                    g2, full2 = got, time.time() - stamp_of(got.header)
            time.sleep(0.002)
        if u is not None:
            print(f"{side}x{side}: /amg/costmap_updates {u.width}x{u.height} "
                  f"({len(u.data) / 1e3:.0f} kB), {upd * 1e3:.1f} ms", flush=True)
        if g2 is not None:
            print(f"{side}x{side}: /amg/costmap again {full2 * 1e3:.0f} ms", flush=True)
        summary.append({"side": side, "full_mb": mb, "full_s": full, "update_s": upd,
                        "update_cells": (u.width * u.height) if u is not None else None,
                        "full_again_s": full2})
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
print(json.dumps(summary))
