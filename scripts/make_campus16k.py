#!/usr/bin/env python3
"""A 16384² campus at 0.1 m (a 1.6 km square) for trying amg at campus scale.

Writes DIR/map.yaml + DIR/map.pgm (a map_server map: streets every 30 m, a building
inset 5 m in every other block) and DIR/obs.csv (`x,y,label`: N answers every 3 m along
the streets, each pass jittered by up to ½ m, a third of them crowd; no `t`, so run amg
with `--time-kernel static`; with `--timed`, `x,y,label,t`: an answer every 3 s within a
pass, the passes a day apart, for amg's default Gaussian time kernel). Needs NumPy.

    python3 scripts/make_campus16k.py DIR [N] [--timed] [--cells C]

N defaults to 100000; `--cells C` makes a C² map instead (e.g. 4096: a 410 m square).
"""
import sys

import numpy as np


def main():
    argv = sys.argv[1:]
    n = 16384
    if "--cells" in argv:
        i = argv.index("--cells")
        n = int(argv[i + 1])
        del argv[i : i + 2]
    args = [a for a in argv if a != "--timed"]
    timed = "--timed" in argv
    out = args[0]
    count = int(args[1]) if len(args) > 1 else 100_000
    res = 0.1
    side = n * res
    img = np.full((n, n), 254, np.uint8)
    streets = np.arange(15.0, side, 30.0)
    for i, a in enumerate(streets[:-1]):
        for j, b in enumerate(streets[:-1]):
            if (i + j) % 2 == 0:
                c0, c1 = int((a + 5) / res), int((a + 25) / res)
                r0, r1 = n - int((b + 25) / res), n - int((b + 5) / res)
                img[r0:r1, c0:c1] = 0
    with open(f"{out}/map.pgm", "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (n, n))
        f.write(img.tobytes())
    with open(f"{out}/map.yaml", "w") as f:
        f.write("image: map.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    rng = np.random.default_rng(7)
    rows, passes = [], 0
    while len(rows) < count:
        first = len(rows)
        for s in streets:
            t = 3.0 * rng.random()
            while t < side and len(rows) < count:
                for x, y in ((t, s), (s, t)):
                    if len(rows) < count:
                        x = min(max(x + rng.random() - 0.5, 0.0), side - 0.01)
                        y = min(max(y + rng.random() - 0.5, 0.0), side - 0.01)
                        label = "crowd" if rng.random() < 0.33 else "free"
                        rows.append((x, y, label, passes * 86_400.0 + 3.0 * (len(rows) - first)))
                t += 3.0
        passes += 1
    with open(f"{out}/obs.csv", "w") as f:
        f.write("x,y,label,t\n" if timed else "x,y,label\n")
        for x, y, label, t in rows:
            f.write(f"{x:.3f},{y:.3f},{label},{t:.0f}\n" if timed else f"{x:.3f},{y:.3f},{label}\n")
    print(f"{len(rows)} answers ({passes} passes) and a {n}x{n} map in {out}")


if __name__ == "__main__":
    main()
