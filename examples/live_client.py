#!/usr/bin/env python3
"""Drives a robot through `amg live` with Python's standard library alone: plan, drive 3 m
along the route, answer what the camera sees 2.5 m ahead (a crowd hidden at CROWD), replan.
Run: python3 examples/live_client.py [path/to/amg] (build amg first: cargo build --release)
"""
import json, math, subprocess, sys

AMG = sys.argv[1] if len(sys.argv) > 1 else "target/release/amg"
START, GOAL, CROWD = (3.0, 3.0), (70.0, 3.0), (38.0, 4.0)
live = subprocess.Popen([AMG, "live", "--map", "examples/campus/map.yaml", "--backend", "cpu"],
                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

def call(method, **params):
    call.id = getattr(call, "id", 0) + 1
    live.stdin.write(json.dumps({"jsonrpc": "2.0", "id": call.id, "method": method, "params": params}) + "\n")
    live.stdin.flush()
    reply = json.loads(live.stdout.readline())
    if "error" in reply:
        raise SystemExit(f"{method}: {reply['error']['message']}")
    return reply["result"]

pose, t = START, 0.0
while math.dist(pose, GOAL) > 3.0:
    plan = call("plan", start=pose, goal=GOAL, t=t)
    walked, i = 0.0, 1
    while i < len(plan["route"]) - 1 and walked < 3.0:  # drive 3 m along the route
        walked += math.dist(plan["route"][i - 1], plan["route"][i])
        i += 1
    (px, py), (nx, ny) = plan["route"][i], plan["route"][min(i + 5, len(plan["route"]) - 1)]
    pose, t, d = (px, py), t + walked, math.dist((px, py), (nx, ny)) or 1.0  # at 1 m/s
    ahead = (px + 2.5 * (nx - px) / d, py + 2.5 * (ny - py) / d)
    label = "crowd" if math.dist(ahead, CROWD) < 6.0 else "free"
    call("observe", answers=[{"x": ahead[0], "y": ahead[1], "label": label, "t": t}])
    print(f"t {t:6.1f} s at ({pose[0]:5.1f}, {pose[1]:5.1f}): {label:5}  route {plan['length']:6.1f} m, "
          f"{plan['ms']['total']:5.1f} ms")
print("at the goal:", call("status")["answers"], "answers")
live.stdin.close()
