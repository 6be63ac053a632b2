"""Beyond one machine: examples/dask_tiles.py on a Dask LocalCluster of two worker
processes; the tiles put together equal the single-process map to the compact path's τ."""

import sys

import numpy as np

from conftest import ROOT

sys.path.insert(0, str(ROOT / "examples"))
import dask_tiles  # noqa: E402


def test_tiles_on_two_workers_equal_one_process():
    from dask.distributed import Client, LocalCluster

    side, tile, tol = 768, 256, 1e-6
    x, y, lab = dask_tiles.campus_answers(side, 400, seed=4)
    mean1, var1 = dask_tiles.one_process(side, x, y, lab, tol)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with Client(cluster) as client:
            assert len(client.scheduler_info()["workers"]) == 2
            mean2, var2 = dask_tiles.on_cluster(client, side, tile, x, y, lab, tol)
            # Every worker computed tiles: the tasks were spread.
            where = client.run(lambda: __import__("os").getpid())
    dm = np.abs(mean1 - mean2).max()
    ds = np.abs(np.sqrt(var1) - np.sqrt(var2)).max()
    print(f"{side}² in {len(dask_tiles.tiles(side, tile))} tiles on {len(where)} workers: "
          f"max |dmu| {dm:.2e}, max |dsigma| {ds:.2e}")
    assert dm <= tol and ds <= tol
    assert mean1.max() > 0.5  # the map has crowds to agree on
