"""Tests for ``--scheduler``: plans and studies on a Dask cluster give what they give locally.

A ``LocalCluster`` (2 worker processes, loopback only) is started here and stopped at the end, so
nothing else needs to run. The part is the study tests' small plate with a hole (two layers, a uniform
field), which the spline planner plans within seconds.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from cam.cli import main  # noqa: E402
from cam.executors import Workers, close_clients  # noqa: E402
from cam.pipeline import PlanOptions  # noqa: E402
from cam.process import load_process  # noqa: E402
from cam.study import build_variants, run_study  # noqa: E402
from geometry.slicing import SliceOptions  # noqa: E402

PLATE_LAYERS = SliceOptions(layer_height=0.45, first_layer_height=0.45)


@pytest.fixture(scope="module")
def cluster():
    cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0", silence_logs=40)
    try:
        yield cl.scheduler_address
    finally:
        close_clients()
        cl.close()


@pytest.fixture(scope="module")
def plate(uniform_plate):
    return uniform_plate


def test_spline_plan_on_the_cluster_gives_the_serial_gcode(cluster, plate):
    """Seeding, fitting (chains), ordering and gap fill of each distinct slice run on the cluster's workers."""
    from cam.gcode import build_gcode
    from cam.pipeline import load_inputs, plan, toolpath_layers

    part, fld = plate
    inputs, process = load_inputs(str(part), str(fld)), load_process(None)
    plans = [plan(inputs, PLATE_LAYERS, process, PlanOptions(alternate="AB", scheduler=scheduler))
             for scheduler in (None, cluster)]
    serial, dask = (build_gcode(toolpath_layers(p), process, summary=p.totals).text for p in plans)
    assert dask == serial and serial.count(";LAYER:") == 2
    assert plans[1].totals == plans[0].totals and plans[1].warnings == plans[0].warnings
    assert [lp.info["configuration"] for lp in plans[1].layers] == ["branches", "loops"]


def test_cli_plan_with_scheduler_writes_the_serial_files_byte_for_byte(cluster, tmp_path):
    from tests.conftest import ROOT

    mbb = str(ROOT / "fixtures" / "mbb" / "too.npz")
    out = {}
    for run, extra in (("serial", []), ("dask", ["--scheduler", cluster])):
        code = main(["-q", "plan", mbb, "--planner", "poisson", "--layer-height", "1.0", "--config", "cfc_marlin",
                     "--out-dir", str(tmp_path / run), *extra])
        assert code == 0
        out[run] = (tmp_path / run / "too.gcode").read_bytes(), json.loads((tmp_path / run / "too.report.json").read_text())
    assert out["dask"][0] == out["serial"][0] and len(out["serial"][0]) > 10000
    assert out["dask"][1]["totals"] == out["serial"][1]["totals"]


def test_study_on_the_cluster_gives_the_local_table_with_a_progress_line_per_variant(cluster, plate):
    part, fld = plate
    variants = build_variants("A,AB", ["road-width=0.9,0.8"], load_process(None), PlanOptions(planner="poisson"),
                              PLATE_LAYERS)
    lines: list[str] = []
    local = run_study(part, fld, variants, jobs=2)
    dask = run_study(part, fld, variants, progress=lines.append, scheduler=cluster)

    def strip(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert strip(dask) == strip(local)
    assert [r["variant"] for r in dask] == [v.name for v in variants]
    assert lines[0].startswith(f"study: 4 variant(s) on the Dask scheduler at {cluster} (2 worker(s))")
    done = sorted(int(line.split()[1].split("/")[0]) for line in lines[1:] if line.startswith("study "))
    assert done == [1, 2, 3, 4] and all("/4 " in line for line in lines[1:])


def _kill_worker_once(marker):
    """Kill the worker process running this the first time (the marker file says it happened)."""
    marker = Path(marker)
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    return os.getpid()


def test_a_task_whose_worker_dies_runs_again_elsewhere(cluster, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import this test file
    try:
        marker = tmp_path / "died"
        [pid] = Workers(scheduler=cluster).map(_kill_worker_once, [str(marker)])
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists() and pid != int(marker.read_text())


def test_results_come_back_in_input_order_and_job_errors_reach_the_caller(cluster):
    from geometry.errors import InputError

    assert Workers(scheduler=cluster).map(abs, [-3, 2, -1]) == [3, 2, 1]
    with pytest.raises(InputError, match="a.stl: bad"):
        Workers(scheduler=cluster).map(_raise_input_error, ["a.stl"])


def _raise_input_error(path):
    from geometry.errors import InputError

    raise InputError(path, "bad")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line_exit_2_and_writes_nothing(plate, tmp_path, capsys, monkeypatch):
    import cam.executors

    monkeypatch.setattr(cam.executors, "CONNECT_TIMEOUT", 1.0)  # the default is 5 s
    part, fld = plate
    address = f"tcp://127.0.0.1:{_free_port()}"
    for cmd in (["plan", str(part), "--field", str(fld), "--layer-height", "0.45"],
                ["study", str(part), "--field", str(fld), "--layer-height", "0.45", "--planner", "poisson"]):
        code = main(["-q", *cmd, "--out-dir", str(tmp_path / "out"), "--scheduler", address])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2
        assert len(err) == 1 and err[0].startswith(f"fiberslice: error: --scheduler: cannot reach the Dask scheduler "
                                                   f"at {address}: "), err
        assert not (tmp_path / "out").exists()
    assert main(["-q", "plan", str(part), "--jobs", "2", "--scheduler", address]) == 2
    assert "not both" in capsys.readouterr().err


def test_without_distributed_the_error_says_how_to_install_it(monkeypatch, plate, tmp_path, capsys):
    part, fld = plate
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    code = main(["-q", "plan", str(part), "--field", str(fld), "--out-dir", str(tmp_path), "--scheduler",
                 "tcp://127.0.0.1:8786"])
    assert code == 2
    assert capsys.readouterr().err.strip() == ('fiberslice: error: --scheduler: running on a Dask cluster needs the '
                                               'distributed package: pip install "fiberslice[dask]"')


def test_the_cli_does_not_import_dask_unless_asked():
    code = ("import sys, cam.cli, cam.executors, cam.pipeline, cam.study; "
            "print(any(m.split('.')[0] in ('dask', 'distributed') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "False"


def test_a_field_pickles_as_its_grid_and_evaluates_the_same_after():
    import pickle

    from cam.pipeline import load_inputs
    from tests.conftest import ROOT

    field = load_inputs(str(ROOT / "fixtures" / "mbb" / "too.npz")).field
    xy = np.random.default_rng(0).uniform((0, 0), (120, 40), (500, 2))
    field.doubled(xy[:3])  # builds the small-batch copies, which must not travel
    data = pickle.dumps(field)
    assert len(data) < field._values.nbytes * 1.2
    back = pickle.loads(data)
    for a, b in zip(field.doubled(xy, grad=True), back.doubled(xy, grad=True)):
        assert np.array_equal(a, b)
    assert np.array_equal(field.doubled(xy[:3])[0], back.doubled(xy[:3])[0])


def _blas_threads(_):
    from threadpoolctl import threadpool_info

    return max((i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"), default=1)


def test_every_job_runs_with_blas_on_one_thread_wherever_it_runs(cluster):
    """OpenBLAS sums differently on 1 and 2 threads, and the fits follow: Dask's workers get
    OMP_NUM_THREADS=1, so every job is pinned to one thread, locally too (24-variant MBB study: 16 variants
    differed before)."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        for workers in (Workers(), Workers(2), Workers(scheduler=cluster)):
            assert workers.map(_blas_threads, range(3)) == [1, 1, 1], workers
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
