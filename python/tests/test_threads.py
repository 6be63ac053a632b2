"""One Session from several Python threads: a ThreadPoolExecutor plans while another
thread observes. Calls run one at a time on the session (the engine holds it behind a
lock, taken with the GIL released), so every route is whole and the end state equals a
session given the same answers in one thread."""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import amg

START, GOAL = (3.0, 3.0), (9.0, 28.0)


def test_planning_while_another_thread_observes_stays_consistent(campus):
    s = amg.Session(campus / "map.yaml", backend="cpu", time_kernel="static")
    rng = np.random.default_rng(11)
    batches = [(rng.uniform(20, 40, 5), rng.uniform(1, 8, 5), rng.integers(0, 2, 5)) for _ in range(30)]
    done = threading.Event()
    accepted = []

    def observer():
        for x, y, lab in batches:
            accepted.append(s.observe(x, y, lab))
        done.set()

    def planner(_):
        routes = []
        while not done.is_set() or not routes:
            r = s.plan(START, GOAL)
            routes.append(r)
        return routes

    with ThreadPoolExecutor(max_workers=4) as pool:
        plans = [pool.submit(planner, i) for i in range(3)]
        obs = pool.submit(observer)
        obs.result()
        routes = [r for p in plans for r in p.result()]
    assert sum(accepted) == 150 and len(s) == 150
    assert len(routes) >= 3
    first, last = routes[0].cells[0], routes[0].cells[-1]
    for r in routes:
        # Every route is whole: same ends, 8-connected steps, its length the steps' sum.
        assert np.array_equal(r.cells[0], first) and np.array_equal(r.cells[-1], last)
        steps = np.abs(np.diff(r.cells, axis=0))
        assert steps.max() <= 1 and (steps.sum(axis=1) > 0).all()
        assert abs(r.length - 0.2 * np.where(steps.sum(axis=1) == 2, np.sqrt(2), 1.0).sum()) < 1e-9

    # The end state is the batch GP of every answer (amg.gp, fitted once), within the
    # incremental updates' bound τ, and a single-threaded session's to rounding of the
    # same bound: no answer lost, none taken twice, no half-made update left behind.
    xs = np.concatenate([b[0] for b in batches])
    ys = np.concatenate([b[1] for b in batches])
    labs = np.concatenate([b[2] for b in batches]).astype(float)
    tol = amg.DEFAULTS["tolerance"]
    m1, v1 = s.layer()
    m_ref, v_ref = amg.gp.predict_grid(xs, ys, labs, shape=m1.shape, resolution=0.2, length_scale=3.0,
                                       signal_var=0.25, noise_var=0.05, tolerance=None)
    dm, dv = np.abs(m1 - m_ref).max(), np.abs(v1 - v_ref).max()
    print(f"after {len(routes)} plans beside 30 observes: max |dmu| {dm:.2e}, max |dvar| {dv:.2e} from the batch GP")
    assert dm <= tol and dv <= tol
    alone = amg.Session(campus / "map.yaml", backend="cpu", time_kernel="static")
    for x, y, lab in batches:
        alone.observe(x, y, lab)
    m2, _ = alone.layer()
    assert np.abs(m1 - m2).max() <= 2 * tol
    a, b = s.plan(START, GOAL), alone.plan(START, GOAL)
    assert abs(a.cost - b.cost) <= 1e-3 * b.cost and np.array_equal(a.cells[-1], b.cells[-1])


def test_the_gil_is_released_while_the_engine_works():
    # A pure-Python counter keeps running while another thread predicts. Held, the GIL
    # would let it run only between switch intervals (5 ms each, a few of them around the
    # call: a few percent of a prediction of a second); released, it runs as it does
    # while the main thread sleeps, slowed only by sharing the cores with the engine.
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 150, 900), rng.uniform(0, 150, 900)
    lab = (x < 75).astype(float)
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    t = threading.Thread(target=spin)
    t.start()
    try:
        c0, t0 = count[0], time.perf_counter()
        time.sleep(0.2)
        rate = (count[0] - c0) / (time.perf_counter() - t0)
        c0, t0 = count[0], time.perf_counter()
        amg.gp.predict_grid(x, y, lab, shape=(1500, 1500), resolution=0.1, length_scale=3.0,
                            signal_var=0.25, noise_var=0.05)
        took = time.perf_counter() - t0
        share = (count[0] - c0) / (rate * took)
    finally:
        stop.set()
        t.join()
    print(f"during a prediction of {took * 1e3:.0f} ms the counter ran at {share:.2f} of its idle rate")
    assert share > 0.1
