#!/usr/bin/env python3
"""amg's cost-to-go field against scikit-image's MCP_Geometric, side by side in one run.

The same 2048 x 2048 grid of random costs 0..252 (seeded) goes to both: to amg as a cost
map file (`amg plan --cost ... --field-out`, whose `--json` time covers the Dijkstra field
and the route read from it), and to scikit-image as the NavFn weights 50 + 0.8·cost with
`MCP_Geometric(weights, fully_connected=True).find_costs([start])` (corner cutting, the
same step cost). The fields are compared cell by cell (limit 1e-9 relative).

Run: python3 benches/plan_vs_skimage.py [--side 2048] [--amg target/release/amg]
(build first with `cargo build --release`; installs scikit-image with pip if missing).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

try:
    import numpy as np
    import skimage
    from skimage.graph import MCP_Geometric
except ImportError:
    subprocess.check_call([sys.executable, "-m", "pip", "install", "--quiet", "scikit-image==0.26.0"])
    import numpy as np
    import skimage
    from skimage.graph import MCP_Geometric

LIMIT = 1e-9


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=2048)
    ap.add_argument("--amg", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "amg"))
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    n = a.side
    rng = np.random.default_rng(2048)
    cost = rng.integers(0, 253, size=(n, n)).astype(np.uint8)
    start = (n // 2, n // 2)
    with tempfile.TemporaryDirectory() as tmp:
        with open(os.path.join(tmp, "c.pgm"), "wb") as f:
            f.write(b"P5\n%d %d\n255\n" % (n, n))
            f.write((255 - cost).tobytes())
        with open(os.path.join(tmp, "c.yaml"), "w") as f:
            f.write("image: c.pgm\nmode: scale\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n"
                    f"occupied_thresh: {252.5 / 255}\nfree_thresh: 0\n"
                    f"amg_costmap:\n  encoding: 255 - cost\n  width: {n}\n  height: {n}\n")
        best = None
        for _ in range(a.repeat):
            out = subprocess.run([a.amg, "plan", "--cost", os.path.join(tmp, "c.yaml"), "--cells",
                                  "--start", f"{start[1]},{start[0]}", "--goal", "0,0", "--corner-cutting",
                                  "--field-out", os.path.join(tmp, "f.npy"), "--json"],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                sys.exit(f"amg failed: {out.stderr}")
            ms = json.loads(out.stdout)["ms"]
            best = ms if best is None else min(best, ms)
        field = np.load(os.path.join(tmp, "f.npy"))
    weights = 50.0 + 0.8 * cost.astype(float)
    sk = None
    for _ in range(a.repeat):
        mcp = MCP_Geometric(weights, fully_connected=True)
        t0 = time.perf_counter()
        cum, _ = mcp.find_costs([start])
        s = time.perf_counter() - t0
        sk = s if sk is None else min(sk, s)
    rel = np.max(np.abs(field - cum) / np.maximum(np.abs(cum), 1.0))
    print(f"inputs: {n}x{n} random costs 0..252, NavFn weights 50 + 0.8c, start {start}, corner cutting")
    print(f"scikit-image {skimage.__version__} MCP_Geometric.find_costs: {sk:.3f} s (best of {a.repeat})")
    print(f"amg plan --field-out (Dijkstra field + route): {best / 1e3:.3f} s (best of {a.repeat})")
    print(f"speed-up: {sk / (best / 1e3):.2f}x")
    print(f"max relative difference {rel:.1e} (limit {LIMIT:.0e})")
    sys.exit(0 if rel <= LIMIT else 1)


if __name__ == "__main__":
    main()
