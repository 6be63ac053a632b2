#!/usr/bin/env python3
"""The paper's loop through `amg ros --camera`, against independent peers: Eclipse Cyclone
DDS (PyPI `cyclonedds`) drives a robot past a crowd, publishing poses and JPEG images;
a model server written here (Python's http.server, OpenAI's /chat/completions, Pillow to
look at the image) answers `crowd` for a red image and `free` for a blue one. Run inside a
private network namespace (the Rust test starts it under `unshare -n`).

usage:
  ros_camera.py run OUT.json DOWN_S AMG_COMMAND...
      starts the model server's port closed (connection refused: the model is down) and
      opens it DOWN_S seconds after `amg ros` starts (AMG_COMMAND gets --endpoint), then
      runs two peers in turn, each in its own process (a DDS participant that leaves
      and one that comes back): `drive`, then `rejoin`; stops amg with SIGINT (Ctrl-C).
  ros_camera.py drive OUT.json    (by `run`) the drive
  ros_camera.py rejoin OUT.json   (by `run`) a new participant: the latched map, an answer

Writes OUT.json: what the model server was asked, what each peer received, amg's stderr
and exit status, for the test to judge.
"""
import base64
import io
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

# The drive: along y = 12 m from x = 22 to 37 m at 2 m/s, heading east; poses every 0.05 s,
# images every 0.1 s; red (a crowd) while 28 <= x <= 33, blue elsewhere; the images in
# 27.8 <= x < 28.4 (where the frame after the third is asked) are bytes that do not decode.
Y, X0, X1, SPEED = 12.0, 22.0, 37.0, 2.0
BAD = (27.8, 28.4)
CROWD = (28.0, 33.0)


def frame_jpeg(k, red):
    """A 64x48 JPEG: red or blue, with a corner block of grey k telling frames apart."""
    from PIL import Image
    img = Image.new("RGB", (64, 48), (220, 30, 30) if red else (30, 30, 220))
    img.paste((k % 256,) * 3, (0, 0, 8, 8))
    out = io.BytesIO()
    img.save(out, format="JPEG", quality=90)
    return out.getvalue()


def serve(port, seen):
    """The model server: OpenAI chat completions, the label from the image's centre."""
    from PIL import Image

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_POST(self):
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            content = body["messages"][0]["content"]
            url = content[1]["image_url"]["url"]
            jpeg = base64.b64decode(url.split(",", 1)[1])
            r, g, _ = Image.open(io.BytesIO(jpeg)).convert("RGB").getpixel((32, 24))
            label = "crowd" if r > 128 and g < 128 else "free"
            seen.append({"path": self.path, "model": body["model"], "prompt": content[0]["text"],
                         "jpeg": base64.b64encode(jpeg).decode(), "label": label,
                         "at": time.time()})
            reply = json.dumps({"id": "x", "object": "chat.completion", "choices": [
                {"index": 0, "message": {"role": "assistant", "content": label},
                 "finish_reason": "stop"}]}).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(reply)))
            self.end_headers()
            self.wfile.write(reply)

    server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def run(out_path, down_s, cmd):
    result = {"errors": []}
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens: the model is down
    seen = []
    amg = subprocess.Popen(cmd + ["--endpoint", f"http://127.0.0.1:{port}/v1"],
                           stderr=subprocess.PIPE, text=True)
    err = []
    threading.Thread(target=lambda: err.extend(amg.stderr), daemon=True).start()
    server = None
    try:
        drive = subprocess.Popen([sys.executable, __file__, "drive", out_path + ".drive"])
        time.sleep(down_s)
        server = serve(port, seen)
        result["server_up"] = time.time()
        if drive.wait(timeout=120) != 0:
            result["errors"].append(f"the drive peer failed: {drive.returncode}")
        rejoin = subprocess.run([sys.executable, __file__, "rejoin", out_path + ".rejoin"],
                                timeout=120)
        if rejoin.returncode != 0:
            result["errors"].append(f"the rejoin peer failed: {rejoin.returncode}")
        for k in ("drive", "rejoin"):
            with open(f"{out_path}.{k}") as fh:
                result[k] = json.load(fh)
    finally:
        amg.send_signal(signal.SIGINT)  # Ctrl-C
        try:
            amg.wait(timeout=10)
        except subprocess.TimeoutExpired:
            amg.kill()
            amg.wait()
        time.sleep(0.2)
        if server is not None:
            server.shutdown()
        result["requests"] = seen
        result["amg_stderr"] = "".join(err)
        result["amg_status"] = amg.returncode
        with open(out_path, "w") as fh:
            json.dump(result, fh)


def peer():
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from ros_types import LATCHED, OccupancyGrid, plain
    dp = DomainParticipant(0)
    costmap = DataReader(dp, Topic(dp, "rt/amg/costmap", OccupancyGrid), qos=LATCHED)
    return dp, plain(100), costmap


def matched(writers, seconds=20):
    end = time.time() + seconds
    while time.time() < end:
        if all(w.get_matched_subscriptions() for w in writers):
            return True
        time.sleep(0.05)
    return False


def drive(out_path):
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from ros_types import (CompressedImage, Point, PointStamped, Pose, PoseWithCovariance,
                           PoseWithCovarianceStamped, Quaternion, header, wait)
    result = {"errors": [], "frames": [], "answers": []}
    dp, plain, costmap = peer()
    pose_w = DataWriter(dp, Topic(dp, "rt/amcl_pose", PoseWithCovarianceStamped), qos=plain)
    image_w = DataWriter(dp, Topic(dp, "rt/camera/image/compressed", CompressedImage), qos=plain)
    answers = {label: DataReader(dp, Topic(dp, f"rt/amg/camera/{label}", PointStamped), qos=plain)
               for label in ("crowd", "free")}
    try:
        if wait(costmap, "/amg/costmap", 40, result["errors"]) is None or not matched([pose_w, image_w]):
            result["errors"].append("amg ros was not discovered")
            return result
        q = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        t0 = time.time()
        steps = int(round((X1 - X0) / SPEED / 0.05))
        for k in range(steps + 1):
            t = t0 + k * 0.05
            x = X0 + SPEED * k * 0.05
            pose_w.write(PoseWithCovarianceStamped(header=header(t), pose=PoseWithCovariance(
                pose=Pose(position=Point(x=x, y=Y, z=0.0), orientation=q), covariance=[0.0] * 36)))
            if k % 2 == 0:
                if BAD[0] <= x < BAD[1]:
                    data, kind = b"\xff\xd8\xff\xe0 this is not a JPEG", "bad"
                else:
                    red = CROWD[0] <= x <= CROWD[1]
                    data, kind = frame_jpeg(k, red), "red" if red else "blue"
                image_w.write(CompressedImage(header=header(t, frame="camera"), format="jpeg", data=list(data)))
                result["frames"].append({"t": t, "x": x, "kind": kind,
                                         "jpeg": base64.b64encode(data).decode()})
            time.sleep(max(0.0, t0 + (k + 1) * 0.05 - time.time()))
        # The answers, as the model comes back (the last frames may wait out an outage).
        want = sum(1 for f in result["frames"] if f["kind"] != "bad")  # an upper bound
        end = time.time() + 30
        last = None
        while time.time() < end:
            for label, reader in answers.items():
                for s in reader.take(N=20):
                    result["answers"].append({"label": label, "x": s.point.x, "y": s.point.y,
                                              "t": s.header.stamp.sec + s.header.stamp.nanosec * 1e-9,
                                              "frame": s.header.frame_id})
                    last = time.time()
            if last is not None and time.time() - last > 4.0 and len(result["answers"]) >= 5:
                break
            if len(result["answers"]) >= want:
                break
            time.sleep(0.05)
        # The full grid after the last answer (at most --publish-rate Hz after a change).
        time.sleep(1.5)
        g = None
        for s in costmap.take(N=10):
            g = s
        if g is None:
            g = wait(costmap, "/amg/costmap after the answers", 5, result["errors"])
        if g is not None:
            result["costmap"] = list(g.data)
            result["width"] = g.info.width
    finally:
        with open(out_path, "w") as fh:
            json.dump(result, fh)
    return result


def rejoin(out_path):
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from ros_types import Point, PointStamped, header, wait
    result = {"errors": []}
    dp, plain, costmap = peer()
    crowd_w = DataWriter(dp, Topic(dp, "rt/amg/crowd", PointStamped), qos=plain)
    try:
        g = wait(costmap, "the latched /amg/costmap", 40, result["errors"])
        if g is None or not matched([crowd_w]):
            result["errors"].append("amg ros was not discovered again")
            return
        result["costmap"] = list(g.data)
        width = g.info.width
        # A crowd answer by the drive's start: the cost there must rise.
        x, y = 24.0, 20.0
        i = int(y / g.info.resolution) * width + int(x / g.info.resolution)
        crowd_w.write(PointStamped(header=header(time.time()), point=Point(x=x, y=y, z=0.0)))
        g2 = wait(costmap, "a cost map with the rejoined peer's answer", 20, result["errors"],
                  accept=lambda s: s.data[i] > g.data[i])
        if g2 is not None:
            result["cell"] = [g.data[i], g2.data[i]]
    finally:
        with open(out_path, "w") as fh:
            json.dump(result, fh)


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "run":
        run(sys.argv[2], float(sys.argv[3]), sys.argv[4:])
    elif mode == "drive":
        drive(sys.argv[2])
    elif mode == "rejoin":
        rejoin(sys.argv[2])
    else:
        sys.exit(f"unknown mode {mode}")
