"""The sweep runner: seeds, errors, and identical results serially and on a 2-worker cluster."""

from __future__ import annotations

import json

import pytest

from flexmpc.errors import InputError
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.sweep import SweepRunner, Task, task_seed


def _boom(x: int) -> int:
    raise RuntimeError(f"bad {x}")


def _neg(x: int) -> int:
    return -x


def _timeless(value):
    """A result without its wall-clock figures (the only things allowed to differ)."""
    if isinstance(value, dict):
        return {k: _timeless(v) for k, v in value.items() if k not in ("wall_s", "solve_time_us")}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    return value


def tiny_sweep(spec) -> list[Task]:
    ref = {"kind": "step", "levels_N": [12.0, 13.0], "hold_s": 0.5}
    tasks = [
        Task(f"adaptive/{name}", closed_loop,
             {"controller": "adaptive", "model": spec, "reference": ref,
              "seed": task_seed(7, f"sweep/{name}"), "plant": plant, "trace_every_steps": 5})
        for name, plant in (("nominal", None), ("stiff", {"flexure_stiffness_N_per_mm": 12.0}),
                            ("fast", {"web_speed_mm_per_s": 20.0}))
    ]
    tasks.append(Task("pid/nominal", closed_loop,
                      {"controller": "pid", "model": None, "reference": ref,
                       "seed": task_seed(7, "sweep/pid")}))
    return tasks


def test_task_seed_depends_on_key_and_base_only():
    assert task_seed(0, "a") == task_seed(0, "a")
    assert task_seed(0, "a") != task_seed(0, "b")
    assert task_seed(0, "a") != task_seed(1, "a")
    assert 0 <= task_seed(123, "table2/M2_P7/step") < 2**31


def test_serial_runner_records_errors_and_keeps_order():
    with SweepRunner(workers=1) as runner:
        out = runner.run([Task("b", _boom, {"x": 1}), Task("a", _neg, {"x": -3})])
    assert list(out) == ["b", "a"]
    assert out["a"].ok and out["a"].value == 3
    assert not out["b"].ok and "RuntimeError: bad 1" in out["b"].error


def test_runner_refuses_duplicate_keys_and_bad_workers():
    with SweepRunner(workers=1) as runner, pytest.raises(InputError, match="unique"):
        runner.run([Task("a", _neg, {"x": 1}), Task("a", _neg, {"x": 2})])
    with pytest.raises(InputError, match="workers"):
        SweepRunner(workers=0)
    with pytest.raises(InputError, match="scheduler"):
        SweepRunner(scheduler="  ")


@pytest.mark.network
# dask warns (UserWarning) when a busy machine makes its servers slow to create their scratch
# directories; that says nothing about the results
@pytest.mark.filterwarnings(
    "ignore:Creating scratch directories is taking a surprisingly long time:UserWarning"
)
def test_serial_and_two_worker_local_cluster_give_identical_results(context):
    tasks = tiny_sweep(context.spec)
    with SweepRunner(workers=1) as runner:
        serial = runner.run(tasks, label="serial")
    progress = []
    with SweepRunner(workers=2, progress=lambda *a: progress.append(a)) as runner:
        assert runner.mode == "local-cluster"
        assert runner.n_workers == 2
        address = runner._client.scheduler.address
        distributed = runner.run(tasks, label="cluster")
    assert address.startswith("tcp://127.0.0.1:")
    assert [p[1] for p in progress] == [1, 2, 3, 4]
    assert list(serial) == list(distributed)
    for key in serial:
        assert serial[key].ok, serial[key].error
        assert distributed[key].ok, distributed[key].error
        a = json.dumps(_timeless(serial[key].value), sort_keys=True)
        b = json.dumps(_timeless(distributed[key].value), sort_keys=True)
        assert a == b, key
    # the variants really differ, so equality is not trivial
    assert serial["adaptive/nominal"].value["rmse_N"] != serial["adaptive/stiff"].value["rmse_N"]


@pytest.mark.network
@pytest.mark.filterwarnings(
    "ignore:Creating scratch directories is taking a surprisingly long time:UserWarning"
)
def test_existing_scheduler_gives_the_serial_results(context):
    import logging

    from distributed import LocalCluster

    tasks = tiny_sweep(context.spec)[-2:]
    with SweepRunner(workers=1) as runner:
        serial = runner.run(tasks)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        with SweepRunner(scheduler=cluster.scheduler_address) as runner:
            assert runner.mode == "scheduler"
            remote = runner.run(tasks)
        # the runner leaves a cluster it did not start running
        assert cluster.scheduler.status.name == "running"
    for key in serial:
        assert remote[key].ok, remote[key].error
        assert _timeless(serial[key].value) == _timeless(remote[key].value)
