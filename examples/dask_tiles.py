#!/usr/bin/env python3
"""A large crowd map computed tile by tile on a Dask cluster through amg.gp.predict_grid.

A crowd layer is local: an answer's kernel reaches the map only within its compact
radius (for amg's defaults, ℓ = 3 m and τ = 1e-6, about 16 m), and it moves the answers
beyond only through the answers between (the posterior's screening). So the map splits
into tiles, each fitted to the answers within a halo around it and predicted alone:
independent tasks, for any engine that maps a function over a list. Here it is Dask's
(``dask.distributed``), with no scheduler of amg's own; the tiles are put back together
and compared with the map computed in one process.

Run:
    python examples/dask_tiles.py [--side 2048] [--answers 2000] [--tile 512] [--workers 2]
    python examples/dask_tiles.py --scheduler tcp://host:8786   (an existing cluster)

Prints the single-process time, the cluster's time, and the largest difference between
the two maps (mean and standard deviation) against τ.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import amg

L, S, N = 3.0, 0.25, 0.05
RES = 0.1
#: The halo around a tile, metres: answers farther than this from every cell of the tile
#: are left out of its fit. Three compact radii: measured on this example's answers (768²
#: cells, 400 answers, tiles of 256²) the tiles' largest |Δμ| from the single map is 7e-5
#: at 24 m, 5e-8 at 36 m, 2e-12 at 48 m, 2e-15 at 60 m; the check below holds it to τ.
HALO = 16 * L


def campus_answers(side: int, n: int, seed: int = 0):
    """n answers uniform over a side × side map of RES cells, crowd inside four discs."""
    rng = np.random.default_rng(seed)
    extent = side * RES
    x, y = rng.uniform(0, extent, n), rng.uniform(0, extent, n)
    lab = np.zeros(n)
    for cx, cy in rng.uniform(0.2 * extent, 0.8 * extent, (4, 2)):
        lab[(x - cx) ** 2 + (y - cy) ** 2 < (0.08 * extent) ** 2] = 1.0
    return x, y, lab


def tiles(side: int, tile: int):
    """The tiles of a side × side grid: (row0, col0, rows, cols), row 0 at the top."""
    return [(r, c, min(tile, side - r), min(tile, side - c))
            for r in range(0, side, tile) for c in range(0, side, tile)]


def predict_tile(args):
    """One task: the tile's mean and variance from the answers within its halo."""
    (r0, c0, h, w), side, x, y, lab, tolerance = args
    # The tile's lower-left corner: rows count down from the top of the whole map.
    ox, oy = c0 * RES, (side - r0 - h) * RES
    near = (x > ox - HALO) & (x < ox + w * RES + HALO) & (y > oy - HALO) & (y < oy + h * RES + HALO)
    if not near.any():
        return (r0, c0, np.zeros((h, w)), np.full((h, w), S))
    mean, var = amg.gp.predict_grid(x[near], y[near], lab[near], shape=(h, w), resolution=RES,
                                    origin=(ox, oy), length_scale=L, signal_var=S, noise_var=N,
                                    tolerance=tolerance)
    return (r0, c0, mean, var)


def assemble(side: int, parts):
    mean, var = np.empty((side, side)), np.empty((side, side))
    for r0, c0, m, v in parts:
        mean[r0:r0 + m.shape[0], c0:c0 + m.shape[1]] = m
        var[r0:r0 + m.shape[0], c0:c0 + m.shape[1]] = v
    return mean, var


def on_cluster(client, side, tile, x, y, lab, tolerance):
    """The map tile by tile on the cluster's workers (the answers sent once)."""
    xs, ys, ls = client.scatter([x, y, lab], broadcast=True)
    futures = client.map(lambda t, xs, ys, ls: predict_tile((t, side, xs, ys, ls, tolerance)),
                         tiles(side, tile), xs=xs, ys=ys, ls=ls, pure=False)
    return assemble(side, client.gather(futures))


def one_process(side, x, y, lab, tolerance):
    return amg.gp.predict_grid(x, y, lab, shape=(side, side), resolution=RES, length_scale=L,
                               signal_var=S, noise_var=N, tolerance=tolerance)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side", type=int, default=2048, help="map side, cells of 0.1 m (default 2048)")
    ap.add_argument("--answers", type=int, default=2000, help="answers (default 2000)")
    ap.add_argument("--tile", type=int, default=512, help="tile side, cells (default 512)")
    ap.add_argument("--workers", type=int, default=2, help="local workers (default 2)")
    ap.add_argument("--scheduler", help="an existing Dask scheduler's address instead of a local cluster")
    a = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    tol = amg.DEFAULTS["tolerance"]
    x, y, lab = campus_answers(a.side, a.answers)
    t0 = time.perf_counter()
    mean1, var1 = one_process(a.side, x, y, lab, tol)
    t_one = time.perf_counter() - t0
    cluster = None if a.scheduler else LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                                                     host="127.0.0.1", dashboard_address=None)
    with Client(a.scheduler or cluster) as client:
        on_cluster(client, min(a.side, a.tile), a.tile, x[:10], y[:10], lab[:10], tol)  # warm the workers
        t0 = time.perf_counter()
        mean2, var2 = on_cluster(client, a.side, a.tile, x, y, lab, tol)
        t_dask = time.perf_counter() - t0
        workers = len(client.scheduler_info()["workers"])
    if cluster:
        cluster.close()
    dm = np.abs(mean1 - mean2).max()
    ds = np.abs(np.sqrt(var1) - np.sqrt(var2)).max()
    n_tiles = len(tiles(a.side, a.tile))
    print(f"{a.side}x{a.side} cells of {RES} m, {a.answers} answers, {n_tiles} tiles of {a.tile}² with a {HALO:g} m halo")
    print(f"one process: {t_one:.3f} s; Dask, {workers} workers: {t_dask:.3f} s ({t_one / t_dask:.2f}x)")
    print(f"max |dmu| {dm:.2e}, max |dsigma| {ds:.2e} (tau {tol:g})")
    if max(dm, ds) > tol:
        raise SystemExit("the tiles differ from the single-process map by more than tau")


if __name__ == "__main__":
    main()
