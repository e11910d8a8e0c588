"""Sweeps on serial, process and Ray backends give identical results; failures name the job."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from typer.testing import CliRunner

from microbot.main import app
from planner.evaluation.executors import JobError, run_jobs

runner = CliRunner()


def _square(x: int) -> int:
    return x * x


def _fails_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x


def _dies_on_two(x: int) -> int:
    if x == 2:
        os._exit(17)
    return x


def test_process_backend_keeps_order_and_names_failures():
    assert run_jobs(_square, range(7), "process", workers=2) == [x * x for x in range(7)]
    with pytest.raises(JobError, match="job item-3 failed: ValueError: three is not allowed"):
        run_jobs(_fails_on_three, range(5), "process", workers=2, name=lambda x: f"item-{x}")
    with pytest.raises(JobError, match="job item-2 failed: its worker process died \\(twice\\)"):
        run_jobs(_dies_on_two, range(4), "process", workers=2, name=lambda x: f"item-{x}")
    with pytest.raises(JobError, match="job 3 failed"):
        run_jobs(_fails_on_three, range(5), "serial")


def _evaluate(*extra):
    res = runner.invoke(app, ["evaluate", "--suite", "free-8", "--seeds", "1",
                              "--controller", "greedy", "--json", *extra])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def _survey(*extra):
    res = runner.invoke(app, ["survey", "--vessel", "data/train-r12-f10.yaml", "--seeds", "2",
                              "--max-steps", "120", "--json", *extra])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def _pairs(*extra):
    res = runner.invoke(app, ["shortest-path", "--vessel", "data/train-r12-f10.yaml",
                              "--pairs", "5", "--seed", "3", "--json", *extra])
    assert res.exit_code == 0, res.output
    result = json.loads(res.stdout)
    del result["summary"]["build_seconds"]  # wall time: the one field that may differ
    return result


def test_process_workers_compile_when_the_main_module_loaded_numba(tmp_path):
    # A spawned worker re-imports the parent's main module; the CLI's loads numba, so numba's
    # pool is sized before the worker starts, and a job that then compiles anything new used
    # to fail ("Cannot set NUMBA_NUM_THREADS ... once the threads have been launched").
    (tmp_path / "jobs.py").write_text(textwrap.dedent("""
        def compile_fresh(x):
            import numba

            @numba.njit
            def plus_one(y):
                return y + 1

            return plus_one(x), numba.get_num_threads()
    """))
    (tmp_path / "main.py").write_text(textwrap.dedent("""
        import numba  # as the CLI's entry point does, through the planner
        from jobs import compile_fresh
        from planner.evaluation.executors import run_jobs

        if __name__ == "__main__":
            print(run_jobs(compile_fresh, [1, 2], backend="process", workers=1))
    """))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    done = subprocess.run([sys.executable, "main.py"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[(2, 1), (3, 1)]"


def test_process_backend_gives_the_serial_json():
    assert _evaluate("--backend", "process", "--workers", "2") == _evaluate()


def test_survey_and_pairs_sweeps_on_processes_give_the_serial_json():
    serial = _survey()
    assert serial["seeds"] == [0, 1] and len(serial["runs"]) == 2
    assert serial["coverage"] == pytest.approx(
        sum(r["coverage"] for r in serial["runs"]) / 2, rel=1e-12)
    assert _survey("--backend", "process", "--workers", "2") == serial
    pairs = _pairs()
    assert [p["pair"] for p in pairs["pairs"]] == list(range(5))
    assert _pairs("--executor", "process", "--workers", "2") == pairs
    # --backend takes the executor's names too, as on evaluate and survey.
    assert _pairs("--backend", "process", "--workers", "2") == pairs


@pytest.mark.parametrize("args, message", [
    (["survey", "--vessel", "data/train-r12-f10.yaml", "--backend", "process"], "add --seeds"),
    (["survey", "--vessel", "data/train-r12-f10.yaml", "--seeds", "0"], "--seeds: must be >= 1"),
    (["survey", "--vessel", "data/train-r12-f10.yaml", "--seeds", "2", "--backend", "dask"],
     "--backend: expected one of serial, process, ray"),
    (["shortest-path", "--vessel", "data/train-r12-f10.yaml", "--backend", "process"],
     "a single query takes --backend grid or scipy or networkx"),
    (["shortest-path", "--vessel", "data/train-r12-f10.yaml", "--pairs", "3",
      "--executor", "mpi"], "--executor: expected one of serial, process, ray"),
])
def test_sweep_options_reject_bad_combinations(args, message):
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert message in res.stderr


ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'microbot[ray]'")


def test_ray_backend_gives_the_serial_json_and_names_failures(tmp_path_factory):
    import sys

    serial = _evaluate()
    # Ray's workers cannot import this test module: ship its functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    # One local cluster for the whole test (starting one costs a minute on a busy machine);
    # the CLI joins it instead of starting its own.
    # Ray's session files (logs, sockets) go under pytest's base temp, not /tmp/ray; a short
    # folder name keeps its socket paths under the 107-byte limit of AF_UNIX.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             _temp_dir=str(tmp_path_factory.mktemp("ray")))
    try:
        assert _evaluate("--backend", "ray", "--workers", "2") == serial
        assert _survey("--backend", "ray") == _survey()
        assert _pairs("--executor", "ray") == _pairs()
        assert run_jobs(_square, range(5), "ray") == [x * x for x in range(5)]
        with pytest.raises(JobError, match="job item-3 failed: ValueError"):
            run_jobs(_fails_on_three, range(5), "ray", name=lambda x: f"item-{x}")
    finally:
        ray.shutdown()
