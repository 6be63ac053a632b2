#!/usr/bin/env python3
"""Draws what a ROS 2 subscriber decodes from `amg ros` (the JSON `ros_peer.py` wrote):
the cost map mask read back as nav2 reads it (cost = round(v·254/100), −1 unknown), row 0
at the bottom as nav_msgs/OccupancyGrid has it, before (left) and after (right) a crowd
answer, each with the /amg/plan received then. Pillow only: white = free, pink → red =
cost, black = lethal, grey-blue = unknown; the path in blue, the answer as a cyan dot.

usage: ros_picture.py PEER.json OUT.png [CROWD_X CROWD_Y]
"""
import json
import sys

from PIL import Image, ImageDraw

r = json.load(open(sys.argv[1]))
crowd = [float(v) for v in sys.argv[3:5]] if len(sys.argv) >= 5 else None
scale, gap = 8, 12


def colour(v):
    if v < 0:
        return (170, 190, 215)
    c = round(v * 254 / 100)
    if c >= 253:
        return (0, 0, 0)
    t = c / 252
    return (255, int(255 - 200 * t ** 0.5), int(255 * (1 - t) ** 2))


def panel(g):
    w, h = g["width"], g["height"]
    im = Image.new("RGB", (w, h))
    px = im.load()
    for row in range(h):          # row 0 of the message is the bottom of the map
        for col in range(w):
            px[col, h - 1 - row] = colour(g["data"][row * w + col])
    return im.resize((w * scale, h * scale), Image.NEAREST)


before, after = r["costmap"], r["after_crowd"]
w, h = before["width"] * scale, before["height"] * scale
out = Image.new("RGB", (2 * w + gap, h + 28), "white")
res, (ox, oy) = before["resolution"], before["origin"]
to_px = lambda x, y: ((x - ox) / res * scale, h - (y - oy) / res * scale)  # noqa: E731
for k, g in enumerate([before, after]):
    out.paste(panel(g), (k * (w + gap), 0))
    d = ImageDraw.Draw(out)
    poses = r["plan"]["poses"] if k == 0 else r.get("plan_after", r["plan"])["poses"]
    pts = [to_px(x, y) for x, y in poses]
    d.line([(x + k * (w + gap), y) for x, y in pts], fill=(30, 60, 220), width=3)
    if k == 1 and crowd:
        cx, cy = to_px(*crowd)
        d.ellipse([cx + w + gap - 6, cy - 6, cx + w + gap + 6, cy + 6], fill=(0, 230, 255), outline="black")
d = ImageDraw.Draw(out)
d.text((2, h + 6), "/amg/costmap as a subscriber decodes it (nav2's read-back), with /amg/plan", fill="black")
d.text((w + gap + 2, h + 6), "after a crowd answer on /amg/crowd (cyan), and the new /amg/plan", fill="black")
out.save(sys.argv[2])
