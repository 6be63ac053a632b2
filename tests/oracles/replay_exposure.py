#!/usr/bin/env python3
"""Recounts the crowd replay's exposure with NumPy, from the raw tracks file: for each
drive (a CSV `drive,t,x,y` of the robot's samples) the person-seconds within RADIUS of the
robot, summed over the recording's frames that fall within the drive, each frame counting
for DT seconds. Frame times come from the frame numbers: (frame - first) / step * DT, the
step being the most common difference between consecutive annotated frames. Prints one
JSON object {"exposure": [per drive, in drive order]}.

usage: replay_exposure.py TRACKS.txt DT SAMPLES.csv RADIUS
"""
import json
import sys

import numpy as np

tracks, dt, samples, radius = sys.argv[1], float(sys.argv[2]), sys.argv[3], float(sys.argv[4])
a = np.loadtxt(tracks)
fr, x, y = a[:, 0], a[:, 2], a[:, 3]
frames = np.unique(fr)
vals, counts = np.unique(np.diff(frames), return_counts=True)
step = vals[np.argmax(counts)]
frame_t = (frames - frames[0]) / step * dt
s = np.loadtxt(samples, delimiter=",", skiprows=1, ndmin=2)
out = []
for d in np.unique(s[:, 0]).astype(int):
    st, sx, sy = s[s[:, 0] == d, 1], s[s[:, 0] == d, 2], s[s[:, 0] == d, 3]
    total = 0.0
    for f, tf in zip(frames, frame_t):
        if tf < st[0] or tf > st[-1]:
            continue
        rx, ry = np.interp(tf, st, sx), np.interp(tf, st, sy)
        here = fr == f
        near = np.hypot(x[here] - rx, y[here] - ry) <= radius
        total += near.sum() * dt
    out.append(total)
print(json.dumps({"exposure": out}))
