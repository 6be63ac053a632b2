"""amg.Session against the CLI on the same inputs, its arrays, files and exceptions."""

import csv
import json
import subprocess

import numpy as np
import pytest
from PIL import Image

import amg

START, GOAL = (3.0, 3.0), (9.0, 28.0)


def campus_answers(campus):
    with open(campus / "observations.csv") as f:
        rows = list(csv.DictReader(f))
    x = np.array([float(r["x"]) for r in rows])
    y = np.array([float(r["y"]) for r in rows])
    t = np.array([float(r["t"]) for r in rows])
    return x, y, [r["label"] for r in rows], t


def test_a_route_equals_amg_map_then_cost_then_plan(amg_bin, campus, tmp_path):
    x, y, labels, t = campus_answers(campus)
    s = amg.Session(campus / "map.yaml", backend="cpu")
    assert s.observe(x, y, labels, t) == len(x)
    route = s.plan(START, GOAL)

    run = lambda *a: subprocess.run([str(amg_bin), *map(str, a)], check=True, capture_output=True, text=True)
    run("map", "--map", campus / "map.yaml", "--observations", campus / "observations.csv",
        "--out", tmp_path / "crowd", "--backend", "cpu")
    run("cost", "--map", campus / "map.yaml", "--layer", tmp_path / "crowd.yaml", "--out", tmp_path / "cost")
    planned = run("plan", "--cost", tmp_path / "cost.yaml", "--start", f"{START[0]},{START[1]}",
                  "--goal", f"{GOAL[0]},{GOAL[1]}", "--out", tmp_path / "route.csv", "--json")
    # The cost as the planner's integer, the same on both sides.
    assert route.units == json.loads(planned.stdout)["units"]
    assert isinstance(route.units, int) and route.units > 0
    with open(tmp_path / "route.csv") as f:
        cli = list(csv.DictReader(f))
    cli_cells = np.array([[int(r["row"]), int(r["col"])] for r in cli])
    cli_points = np.array([[float(r["x"]), float(r["y"])] for r in cli])
    print(f"session: {len(route)} cells, cost {route.cost:.3f}, length {route.length:.3f} m; amg plan: {len(cli)} cells")
    assert np.array_equal(route.cells, cli_cells)
    assert np.allclose(route.points, cli_points, atol=1e-9)
    # The cost maps are the same bytes: amg cost's PGM is 255 - cost, row 0 at the top.
    pgm = 255 - np.asarray(Image.open(tmp_path / "cost.pgm"), dtype=np.int16)
    assert np.array_equal(s.cost_map().astype(np.int16), pgm)
    # And the layer is amg map's, read back with NumPy.
    mean, var = s.layer()
    assert np.abs(mean - np.load(tmp_path / "crowd_mean.npy")).max() <= 1e-12
    assert np.abs(var - np.load(tmp_path / "crowd_var.npy")).max() <= 1e-12


def test_the_status_is_amg_lives(amg_bin, campus):
    x, y, labels, t = campus_answers(campus)
    s = amg.Session(campus / "map.yaml", backend="cpu")
    s.observe(x[:2], y[:2], labels[:2], t[:2])
    s.plan(START, GOAL)
    requests = [
        {"jsonrpc": "2.0", "id": 1, "method": "observe",
         "params": {"answers": [{"x": x[i], "y": y[i], "label": labels[i], "t": t[i]} for i in range(2)]}},
        {"jsonrpc": "2.0", "id": 2, "method": "plan", "params": {"start": list(START), "goal": list(GOAL)}},
        {"jsonrpc": "2.0", "id": 3, "method": "status"},
    ]
    out = subprocess.run([str(amg_bin), "live", "--map", str(campus / "map.yaml"), "--backend", "cpu"],
                         input="\n".join(json.dumps(r) for r in requests) + "\n",
                         capture_output=True, text=True, check=True).stdout.splitlines()
    live = json.loads(out[2])["result"]
    mine = s.status()
    assert set(mine) == set(live) - {"journal"}
    for k in ("answers", "cells", "width", "height", "resolution", "backend", "at"):
        assert mine[k] == live[k], k
    assert mine["layers"][0]["used"] == live["layers"][0]["used"] == 2
    assert len(s) == 2


def test_layers_and_cost_maps_are_snapshots(campus):
    s = amg.Session(campus / "map.yaml", backend="cpu", time_kernel="static")
    s.observe([31.9], [3.1], ["crowd"])
    mean, var = s.layer()
    assert mean.shape == var.shape == (300, 400) and mean.dtype == np.float64
    costs = s.cost_map()
    assert costs.shape == (300, 400) and costs.dtype == np.uint8
    mean[:] = -1.0
    costs[:] = 0
    again, _ = s.layer()
    assert not np.shares_memory(again, mean) and again.max() > 0.5
    assert s.cost_map().max() == 254  # walls are lethal again: the session's own map
    # A new answer changes the next snapshot, not the one already taken.
    before, _ = s.layer()
    s.observe([60.0], [40.0], [1])
    after, _ = s.layer()
    r, c = 300 - 1 - int(40.0 / 0.2), int(60.0 / 0.2)
    assert after[r, c] > before[r, c] + 0.5


def test_save_writes_files_numpy_and_pillow_open(campus, tmp_path):
    s = amg.Session(campus / "map.yaml", backend="cpu", time_kernel="static")
    s.observe([31.9, 35.3], [3.1, 3.1], ["crowd", "crowd"])
    files = s.save(tmp_path / "now")
    names = [f.rsplit("/", 1)[-1] for f in files]
    assert names == ["now_crowd_mean.npy", "now_crowd_var.npy", "now_crowd.yaml", "now_crowd.pgm",
                     "now_crowd.png", "now_cost.yaml", "now_cost.pgm", "now_cost.png"]
    mean, _ = s.layer()
    assert np.array_equal(np.load(files[0]), mean)
    assert Image.open(files[4]).size[0] > 0 and Image.open(files[7]).size[0] > 0


def room_map():
    """A 40 x 30 map of 0.5 m cells: a wall along x = 10 m with a gap at the top, and a
    closed room in the bottom-right corner (x 15.5-19 m, y 1-4.5 m inside)."""
    occ = np.zeros((30, 40), dtype=bool)
    occ[6:, 20] = True  # the wall, rows 6.. (the gap is rows 0-5, the top)
    occ[20:29, 30:39] = True
    occ[21:28, 31:38] = False  # the room's inside, walled all round
    return amg.Map(occ, 0.5, (0.0, 0.0))


def test_a_map_from_an_array_plans_through_the_gap():
    m = room_map()
    assert m.shape == (30, 40) and m.resolution == 0.5 and m.origin == (0.0, 0.0)
    s = amg.Session(m, backend="cpu", inflation_radius=0.3, inscribed_radius=0.1)
    route = s.plan((2.0, 2.0), (13.0, 2.0))
    assert route.cells[:, 0].min() <= 5  # through the gap at the top
    assert route.points.shape == (len(route), 2)
    assert np.allclose(route.points[0], (2.25, 2.25)) and np.allclose(route.points[-1], (13.25, 2.25))
    assert route.length > 2 * (29 - 5 - 4) * 0.5  # up to the gap and back down


def test_every_exception_carries_what_is_at_fault(campus, tmp_path):
    assert issubclass(amg.OutsideError, amg.PlanError)
    assert issubclass(amg.BlockedError, amg.PlanError) and issubclass(amg.UnreachableError, amg.PlanError)
    assert issubclass(amg.PlanError, amg.AmgError) and issubclass(amg.AnswerError, amg.AmgError)
    assert issubclass(amg.MapError, amg.AmgError) and issubclass(amg.AmgError, Exception)
    s = amg.Session(room_map(), backend="cpu", inflation_radius=0.3, inscribed_radius=0.1)
    with pytest.raises(amg.OutsideError) as e:
        s.plan((2.0, 2.0), (-5.0, 3.0))
    assert e.value.endpoint == "goal" and "outside the map" in str(e.value)
    with pytest.raises(amg.BlockedError) as e:
        s.plan((10.25, 2.25), (2.0, 2.0))  # on the wall, column 20
    assert e.value.endpoint == "start" and e.value.cell == (29 - 4, 20)
    with pytest.raises(amg.UnreachableError) as e:
        s.plan((2.0, 2.0), (17.25, 2.75))  # inside the closed room
    assert e.value.cell == (29 - 5, 34) and e.value.start == (29 - 4, 4)
    with pytest.raises(amg.AnswerError) as e:
        s.observe([1.0, 100.0], [1.0, 1.0], ["crowd", "free"], t=[0.0, 1.0])
    assert e.value.index == 1 and "outside the map" in str(e.value)
    assert len(s) == 0  # none of the batch was taken
    with pytest.raises(amg.AnswerError) as e:
        s.observe([1.0], [1.0], ["crowd"])  # the default Gaussian time kernel needs t
    assert e.value.index == 0
    s.observe([1.0], [1.0], ["crowd"], t=[10.0])
    with pytest.raises(amg.AnswerError) as e:
        s.observe([2.0], [1.0], ["crowd"], t=[10.0 * 1e9])  # nanoseconds read as seconds
    assert "jump" in str(e.value)
    assert s.observe([2.0], [1.0], ["crowd"], t=[10.0 * 1e9], accept_time_jump=True) == 1
    with pytest.raises(amg.MapError):
        amg.Session(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("image: nothing.pgm\nresolution: -1\n")
    with pytest.raises(amg.MapError) as e:
        amg.Map.read(tmp_path / "bad.yaml")
    assert "bad.yaml" in str(e.value)


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda s: s.observe([1.0, np.nan], [1.0, 1.0], ["crowd", "free"], t=[0, 1]), "x[1] is nan"),
        (lambda s: s.observe([1.0], [1.0, 2.0], ["crowd"], t=[0]), "y has shape"),
        (lambda s: s.observe(["a"], [1.0], ["crowd"], t=[0]), "x must be numbers"),
        (lambda s: s.observe([1.0], [1.0], ["perhaps"], t=[0]), "labels[0]"),
        (lambda s: s.observe([1.0], [1.0], [0.5], t=[0]), "label[0] is 0.5"),
        (lambda s: s.observe([1.0], [1.0], ["crowd", "free"], t=[0]), "label has shape"),
        (lambda s: s.observe([1.0], [1.0], ["crowd"], t=[np.inf]), "t[0] is inf"),
        (lambda s: s.plan((1.0, np.nan), (2.0, 2.0)), "start[1] is nan"),
        (lambda s: s.plan((1.0, 2.0, 3.0), (2.0, 2.0)), "start must be (x, y)"),
        (lambda s: s.plan((1.0, 2.0), (2.0, 2.0), t=np.nan), "t must be"),
        (lambda s: amg.Session(room_map(), backend="quantum"), "backend"),
        (lambda s: amg.Session(room_map(), length_scale=-3.0), "length"),
        (lambda s: amg.Session(room_map(), weights=(1.0,)), "weights"),
        (lambda s: amg.Session(room_map(), time_kernel="hourly"), "time_kernel"),
        (lambda s: amg.Session(42), "map must be"),
        (lambda s: amg.Map(np.zeros((3, 3)), 1.0), "bool"),
        (lambda s: amg.Map(np.zeros(3, dtype=bool), 1.0), "2-D"),
        (lambda s: amg.Map(np.zeros((3, 3), dtype=bool), -1.0), "resolution"),
    ],
)
def test_bad_input_raises_value_error_and_the_interpreter_survives(call, words):
    s = amg.Session(room_map(), backend="cpu")
    with pytest.raises(ValueError) as e:
        call(s)
    assert words in str(e.value), str(e.value)
    # The session is still whole after a refused call.
    assert s.observe([1.0], [1.0], ["free"], t=[0.0]) == 1
