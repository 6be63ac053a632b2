#!/usr/bin/env python3
"""An independent ROS 2 peer for `amg ros`, on Eclipse Cyclone DDS (PyPI `cyclonedds`),
with the ROS message types declared here as IDL structs. Run inside a private network
namespace (the Rust test starts it under `unshare -n`): DDS discovery multicasts.

It starts `amg ros`, then:
1. reads /amg/costmap (reliable, transient-local, keep last 1, as nav2 subscribes to a
   filter mask) and /amg/costmap_filter_info;
2. publishes a pose on /amcl_pose and a goal on /goal_pose and reads /amg/plan;
3. publishes a crowd answer on /amg/crowd and waits for a cost map whose cell there rose.

usage: ros_peer.py OUT.json AMG_COMMAND...
Prints nothing on success but OUT.json: what it received, for the test to judge.
"""
import json
import subprocess
import sys
import time

import ros_types

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from ros_types import (LATCHED, CostmapFilterInfo, OccupancyGrid, Path, Point, PointStamped, Pose,
                       PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, header,
                       plain)
from ros_types import wait as wait_for


out_path, cmd = sys.argv[1], sys.argv[2:]
result = {"errors": []}
latched, plain = LATCHED, plain()

amg = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
dp = DomainParticipant(0)
costmap = DataReader(dp, Topic(dp, "rt/amg/costmap", OccupancyGrid), qos=latched)
info = DataReader(dp, Topic(dp, "rt/amg/costmap_filter_info", CostmapFilterInfo), qos=latched)
plan = DataReader(dp, Topic(dp, "rt/amg/plan", Path), qos=latched)
pose_w = DataWriter(dp, Topic(dp, "rt/amcl_pose", PoseWithCovarianceStamped), qos=plain)
goal_w = DataWriter(dp, Topic(dp, "rt/goal_pose", PoseStamped), qos=plain)
crowd_w = DataWriter(dp, Topic(dp, "rt/amg/crowd", PointStamped), qos=plain)
# The burst's writer keeps all it sends until acknowledged, so that a loss is the node's.
free_w = DataWriter(dp, Topic(dp, "rt/amg/free", PointStamped), qos=ros_types.plain(1000))
BURST = 200


def wait(reader, what, seconds, accept=lambda s: True):
    return wait_for(reader, what, seconds, result["errors"], accept)


def grid_json(g):
    return {"width": g.info.width, "height": g.info.height, "resolution": g.info.resolution,
            "origin": [g.info.origin.position.x, g.info.origin.position.y],
            "frame": g.header.frame_id, "data": list(g.data)}


try:
    g = wait(costmap, "/amg/costmap", 40)
    if g is not None:
        result["costmap"] = grid_json(g)
    f = wait(info, "/amg/costmap_filter_info", 10)
    if f is not None:
        result["filter_info"] = {"type": f.type, "topic": f.filter_mask_topic, "base": f.base,
                                 "multiplier": f.multiplier, "frame": f.header.frame_id}
    start, goal = json.loads(sys.stdin.readline())
    q = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    p = None
    for _ in range(20):  # until the node has seen the pose and the goal
        pose_w.write(PoseWithCovarianceStamped(
            header=header(), pose=PoseWithCovariance(pose=Pose(position=Point(x=start[0], y=start[1], z=0.0),
                                                               orientation=q), covariance=[0.0] * 36)))
        goal_w.write(PoseStamped(header=header(), pose=Pose(position=Point(x=goal[0], y=goal[1], z=0.0),
                                                            orientation=q)))
        p = wait(plan, "/amg/plan", 1)
        if p is not None:
            result["errors"] = [e for e in result["errors"] if "/amg/plan" not in e]
            break
    if p is not None:
        result["plan"] = {"frame": p.header.frame_id,
                          "poses": [[s.pose.position.x, s.pose.position.y] for s in p.poses]}
    # Bad goals: off the map, in another frame, inside a closed box (unreachable).
    for gx, gy, frame in [(1e6, 5.0, "map"), (goal[0], goal[1], "odom"), (37.0, 28.0, "map")]:
        goal_w.write(PoseStamped(header=header(frame=frame), pose=Pose(position=Point(x=gx, y=gy, z=0.0),
                                                                 orientation=q)))
        time.sleep(0.3)
    # The good goal again (an unreachable one was dropped), and its route.
    goal_w.write(PoseStamped(header=header(), pose=Pose(position=Point(x=goal[0], y=goal[1], z=0.0),
                                                        orientation=q)))
    wait(plan, "/amg/plan for the goal again", 10)
    # A crowd answer in the middle of the route: the cost there must rise.
    crowd = json.loads(sys.stdin.readline())
    crowd_w.write(PointStamped(header=header(), point=Point(x=crowd[0], y=crowd[1], z=0.0)))
    crowd_w.write(PointStamped(header=header(frame="odom"), point=Point(x=crowd[0], y=crowd[1], z=0.0)))
    crowd_w.write(PointStamped(header=header(), point=Point(x=float("nan"), y=1.0, z=0.0)))
    crowd_w.write(PointStamped(header=header(), point=Point(x=1e6, y=1.0, z=0.0)))
    # A zero stamp (a header left unset) after the wall-clock ones: a jump of decades.
    crowd_w.write(PointStamped(header=header(t=0.0), point=Point(x=crowd[0], y=crowd[1], z=0.0)))
    # A burst of free answers, faster than the node takes them: none may be lost.
    for k in range(BURST):
        free_w.write(PointStamped(header=header(), point=Point(x=1.0 + 0.25 * (k % 40), y=20.0 + 0.5 * (k // 40), z=0.0)))
    before = result.get("costmap")
    if before is not None:
        w = before["width"]
        col = int((crowd[0] - before["origin"][0]) / before["resolution"])
        row = int((crowd[1] - before["origin"][1]) / before["resolution"])
        i = row * w + col
        g2 = wait(costmap, "a cost map with the crowd answer", 20,
                  accept=lambda s: s.data[i] > before["data"][i])
        if g2 is not None:
            result["after_crowd"] = grid_json(g2)
        # The route moves off the new crowd (a new /amg/plan), if it can.
        old = result.get("plan", {}).get("poses")
        p2 = wait(plan, "a new /amg/plan", 5,
                  accept=lambda s: [[q.pose.position.x, q.pose.position.y] for q in s.poses] != old)
        if p2 is not None:
            result["plan_after"] = {"poses": [[q.pose.position.x, q.pose.position.y] for q in p2.poses]}
        else:
            result["errors"] = [e for e in result["errors"] if "a new /amg/plan" not in e]
finally:
    amg.terminate()
    try:
        _, err = amg.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        amg.kill()
        _, err = amg.communicate()
    result["amg_stderr"] = err
    result["amg_status"] = amg.returncode
    with open(out_path, "w") as fh:
        json.dump(result, fh)
