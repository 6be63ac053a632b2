#!/usr/bin/env python3
"""amg's CPU crowd layer against scikit-learn, side by side in one run.

The same inputs go to both: a 1024 x 1024 map of 0.1 m cells (a 102.4 m square, all free)
and 500 crowd/free answers spread over it (seeded uniform positions; crowd inside two
discs), with amg's default hyperparameters (S = 0.25, L = 3 m, N = 0.05). amg runs as
`amg map --json` (its own predict time is read from the summary; the process wall time is
shown too); scikit-learn's GaussianProcessRegressor with kernel
ConstantKernel(S, "fixed") * RBF(L, "fixed"), alpha = N, optimizer = None predicts
mean and std with return_std=True in batches of 65,536 cells. Then the two are compared
cell by cell (limit 1e-6 on mean and std).

Run: python3 benches/vs_sklearn.py [--side 1024] [--obs 500] [--amg target/release/amg]
     python3 benches/vs_sklearn.py --table   (the rbf_predict bench's sizes, as a table)
(build first with `cargo build --release`; installs scikit-learn with pip if missing).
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
    import sklearn
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
except ImportError:
    subprocess.check_call([sys.executable, "-m", "pip", "install", "--quiet", "scikit-learn==1.9.1"])
    import numpy as np
    import sklearn
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

S, L, N = 0.25, 3.0, 0.05
RES = 0.1
BATCH = 65536
LIMIT = 1e-6


def measure(side, n_obs, amg, repeat, run_sklearn=True):
    """Runs amg and (unless told not to) scikit-learn on one input; returns a dict of figures."""
    rng = np.random.default_rng(2025)
    side_m = side * RES
    pts = rng.uniform(0, side_m, size=(n_obs, 2))
    crowds = np.array([[0.3, 0.6], [0.7, 0.25]]) * side_m
    d = np.min(np.linalg.norm(pts[:, None] - crowds[None], axis=2), axis=1)
    y = (d < 0.08 * side_m).astype(float)

    with tempfile.TemporaryDirectory() as tmp:
        with open(os.path.join(tmp, "map.pgm"), "wb") as f:
            f.write(b"P5\n%d %d\n255\n" % (side, side))
            f.write(bytes([254]) * (side * side))
        with open(os.path.join(tmp, "map.yaml"), "w") as f:
            f.write(f"image: map.pgm\nresolution: {RES}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.25\n")
        with open(os.path.join(tmp, "obs.csv"), "w") as f:
            f.write("x,y,label\n")
            for (px, py), lab in zip(pts, y):
                f.write(f"{float(px)!r},{float(py)!r},{int(lab)}\n")
        best = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = subprocess.run([amg, "map", "--map", os.path.join(tmp, "map.yaml"),
                                  "--observations", os.path.join(tmp, "obs.csv"),
                                  "--out", os.path.join(tmp, "crowd"), "--json", "-q",
                                  "--length-scale", str(L), "--signal-var", str(S), "--noise-var", str(N)],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                sys.exit(f"amg failed: {out.stderr}")
            wall = time.perf_counter() - t0
            s = json.loads(out.stdout)
            if best is None or s["predict_ms"] < best[0]["predict_ms"]:
                best = (s, wall)
        summary, wall = best
        mu_amg = np.load(os.path.join(tmp, "crowd_mean.npy"))
        sd_amg = np.sqrt(np.load(os.path.join(tmp, "crowd_var.npy")))
    r = {"side": side, "obs": n_obs, "summary": summary, "amg_s": summary["predict_ms"] / 1e3, "wall": wall}
    if not run_sklearn:
        return r

    kernel = ConstantKernel(S, "fixed") * RBF(L, "fixed")
    gpr = GaussianProcessRegressor(kernel=kernel, alpha=N, optimizer=None, normalize_y=False)
    t0 = time.perf_counter()
    gpr.fit(pts, y)
    r["sk_fit_s"] = time.perf_counter() - t0
    cols = (np.arange(side) + 0.5) * RES
    rows = (side - 1 - np.arange(side) + 0.5) * RES
    mu = np.empty(side * side)
    sd = np.empty(side * side)
    t0 = time.perf_counter()
    for start in range(0, side * side, BATCH):
        idx = np.arange(start, min(start + BATCH, side * side))
        q = np.column_stack([cols[idx % side], rows[idx // side]])
        mu[idx], sd[idx] = gpr.predict(q, return_std=True)
    r["sk_s"] = time.perf_counter() - t0
    r["dmu"] = float(np.max(np.abs(mu.reshape(side, side) - mu_amg)))
    r["dsd"] = float(np.max(np.abs(sd.reshape(side, side) - sd_amg)))
    return r


# scikit-learn's predict costs about this many seconds per cell and squared observation
# here (1024^2 cells, 500 observations: 17.6 s); sizes estimated above SKLEARN_LIMIT_S are
# left out of the table.
SKLEARN_S_PER_CELL_OBS2 = 6.7e-11
SKLEARN_LIMIT_S = 120.0


def table(amg, repeat):
    print(f"| cells | observations | scikit-learn predict (s) | amg predict (s) | speed-up | max abs diff mean / std |")
    print("|---|---|---|---|---|---|")
    ok = True
    for side in [256, 1024, 2048]:
        for n in [100, 1000]:
            est = side * side * n * n * SKLEARN_S_PER_CELL_OBS2
            run_sk = est <= SKLEARN_LIMIT_S
            r = measure(side, n, amg, repeat, run_sklearn=run_sk)
            if run_sk:
                ok &= r["dmu"] <= LIMIT and r["dsd"] <= LIMIT
                print(f"| {side}² | {n} | {r['sk_s']:.3f} | {r['amg_s']:.3f} | {r['sk_s'] / r['amg_s']:.1f}× "
                      f"| {r['dmu']:.1e} / {r['dsd']:.1e} |", flush=True)
            else:
                print(f"| {side}² | {n} | left out (about {est:.0f} s estimated) | {r['amg_s']:.3f} | | |", flush=True)
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=1024)
    ap.add_argument("--obs", type=int, default=500)
    ap.add_argument("--amg", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "amg"))
    ap.add_argument("--repeat", type=int, default=3, help="amg runs; the fastest counts")
    ap.add_argument("--table", action="store_true", help="the rbf_predict bench's sizes, as a markdown table")
    a = ap.parse_args()
    print(f"scikit-learn {sklearn.__version__}, numpy {np.__version__}; S={S} L={L} N={N}, cells of {RES} m")
    if a.table:
        sys.exit(0 if table(a.amg, a.repeat) else 1)
    r = measure(a.side, a.obs, a.amg, a.repeat)
    summary = r["summary"]
    print(f"inputs: {a.side}x{a.side} cells of {RES} m, {a.obs} observations spread over the map")
    print(f"scikit-learn: fit {r['sk_fit_s']*1e3:.1f} ms, predict(return_std=True) {r['sk_s']:.3f} s")
    print(f"amg (compact, tolerance {summary['tolerance']}, radius {summary['radius_m']:.2f} m, "
          f"{summary['mean_neighbours']:.1f} observations a tile): fit {summary['fit_ms']:.1f} ms, "
          f"predict {r['amg_s']:.3f} s (process wall {r['wall']:.3f} s incl. reading, writing files and PNG)")
    print(f"speed-up (predict): {r['sk_s'] / r['amg_s']:.1f}x   (process wall: {r['sk_s'] / r['wall']:.1f}x)")
    print(f"max |mean difference| {r['dmu']:.2e}, max |std difference| {r['dsd']:.2e} (limit {LIMIT:.0e})")
    ok = r["dmu"] <= LIMIT and r["dsd"] <= LIMIT
    print("agreement: " + ("ok" if ok else "FAILED"))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
