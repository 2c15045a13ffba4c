"""Executors: local pool and Dask (local cluster, scheduler address) share run_tasks; retries."""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys

import pytest

from .reliability_helpers import cli_args, leftovers, output_files, seed_created
from kitti_prep.build import executors
from kitti_prep.build.builder import build
from kitti_prep.cli import main
from kitti_prep.stages.pipeline_config import load_pipeline
from kitti_prep.errors import ConfigError, CorruptFileError, TaskError
from kitti_prep.build.executors import FAULT_ENV, make_executor, run_tasks


def _config(path):
    return load_pipeline(path).with_stage_params("egomotion", source="gt")


@pytest.fixture(scope="module")
def fault_marker(tmp_path_factory):
    """The worker-kill hook, disarmed (marker present) for every process started from here on;
    a test arms it by deleting the marker."""
    marker = tmp_path_factory.mktemp("fault") / "killed"
    marker.write_text("disarmed")
    old = os.environ.get(FAULT_ENV)
    os.environ[FAULT_ENV] = f"3:{marker}"
    yield marker
    if old is None:
        os.environ.pop(FAULT_ENV, None)
    else:
        os.environ[FAULT_ENV] = old


@pytest.fixture
def armed(fault_marker):
    """Arm the hook for one test: the first task to decode its 3rd frame kills its process."""
    fault_marker.unlink()
    yield fault_marker
    if not fault_marker.exists():  # never fired: disarm, or a later in-process build dies
        fault_marker.write_text("disarmed")


@pytest.fixture(scope="module")
def dask_cluster(fault_marker):
    """A running 2-worker Dask cluster, reached through its scheduler address only."""
    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    yield cluster
    cluster.close()


@pytest.mark.dask
def test_run_tasks_dask_local_cluster_equals_in_process_build(odo_tree, odo_pipeline, reference,
                                                              tmp_path):
    out = tmp_path / "dask"
    seed_created(reference, out)
    assert main(cli_args(odo_tree, out, "--executor", "dask", "--workers", "2",
                         split=odo_pipeline)) == 0
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == []


@pytest.mark.dask
def test_run_tasks_dask_scheduler_address_equals_in_process_build(odo_tree, odo_pipeline,
                                                                  reference, dask_cluster,
                                                                  tmp_path):
    out = tmp_path / "sched"
    seed_created(reference, out)
    assert main(cli_args(odo_tree, out, "--executor", "dask", "--scheduler",
                         dask_cluster.scheduler_address, split=odo_pipeline)) == 0
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == []


@pytest.mark.dask
def test_run_tasks_dask_worker_killed_mid_task_is_rerun(odo_tree, odo_pipeline, reference,
                                                        dask_cluster, armed, tmp_path):
    out = tmp_path / "killed"
    seed_created(reference, out)
    with make_executor("dask", scheduler=dask_cluster.scheduler_address) as ex:
        report = build(_config(odo_pipeline), odo_tree, out, executor=ex, retries=1)
    assert armed.read_text().isdigit()  # a worker did die
    assert report.n_shards == 5 and report.tasks_reused == 0
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == []


def test_run_tasks_local_pool_worker_killed_mid_task_is_retried(odo_tree, odo_pipeline,
                                                                reference, armed, tmp_path):
    out = tmp_path / "pool"
    seed_created(reference, out)
    lines = []
    report = build(_config(odo_pipeline), odo_tree, out, workers=2, retries=1,
                   warn=lines.append)
    assert armed.read_text().isdigit()
    assert any("BrokenProcessPool" in line and "trying again" in line for line in lines)
    assert report.n_shards == 5 and report.n_triplets == 28
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == []


def test_run_tasks_worker_killed_without_retries_is_one_clear_line(odo_tree, odo_pipeline,
                                                                   armed, tmp_path, capsys):
    out = tmp_path / "noretry"
    code = main(cli_args(odo_tree, out, "--workers", "2", split=odo_pipeline))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "failed after 1 try" in err[0] and "BrokenProcessPool" in err[0]
    assert str(out) in err[0] and "--retries" in err[0]
    assert not (out / "manifest.json").exists() and leftovers(out) == []
    # the rerun resumes: the tasks that finished are reused
    report = build(_config(odo_pipeline), odo_tree, out)
    assert report.n_shards == 5 and leftovers(out) == []


def test_run_tasks_in_process_retries_a_transient_failure(odo_tree, odo_pipeline, reference,
                                                          monkeypatch, tmp_path):
    import kitti_prep.build.tasks as task_module

    real, calls = task_module.run_task, []

    def flaky(task, **kwargs):
        calls.append(task.index)
        if calls.count(task.index) == 1 and task.index == 2:
            raise RuntimeError("transient trouble")
        return real(task, **kwargs)

    monkeypatch.setattr(task_module, "run_task", flaky)
    out = tmp_path / "flaky"
    seed_created(reference, out)
    lines = []
    build(_config(odo_pipeline), odo_tree, out, retries=1, warn=lines.append)
    assert calls == [0, 1, 2, 2, 3, 4]
    assert lines == ["task 2 failed (RuntimeError: transient trouble); trying again"]
    assert output_files(out) == output_files(reference)
    with pytest.raises(TaskError, match=r"task 2 \(shard-00002.h5 in .*\) failed after 1 try: "
                                        r"RuntimeError: transient trouble"):
        calls.clear()
        build(_config(odo_pipeline), odo_tree, tmp_path / "flaky0", retries=0)


def test_run_tasks_does_not_retry_kitti_prep_errors(odo_tree, odo_pipeline, monkeypatch,
                                                    tmp_path):
    import kitti_prep.build.tasks as task_module

    calls = []

    def broken(task, **kwargs):
        calls.append(task.index)
        raise CorruptFileError("image x.png is not a readable PNG")

    monkeypatch.setattr(task_module, "run_task", broken)
    with pytest.raises(CorruptFileError, match="x.png"):
        build(_config(odo_pipeline), odo_tree, tmp_path / "out", retries=3)
    assert calls == [0]


def test_run_tasks_any_concurrent_futures_executor(odo_tree, odo_pipeline, reference, tmp_path):
    out = tmp_path / "threads"
    seed_created(reference, out)
    with cf.ThreadPoolExecutor(2) as pool:
        report = build(_config(odo_pipeline), odo_tree, out, executor=pool)
    assert report.n_shards == 5
    assert output_files(out) == output_files(reference)


def test_run_tasks_skips_tasks_whose_output_exists(odo_tree, odo_pipeline, reference, tmp_path):
    out = tmp_path / "again"
    seed_created(reference, out)
    build(_config(odo_pipeline), odo_tree, out)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("shard-*")}
    report = build(_config(odo_pipeline), odo_tree, out)
    assert report.tasks_reused == report.n_shards == 5
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("shard-*")} == stamps
    assert output_files(out) == output_files(reference)


def test_run_tasks_progress_shows_tasks_and_frame_rate(odo_tree, odo_pipeline, tmp_path, capsys):
    build(_config(odo_pipeline), odo_tree, tmp_path / "out", progress=True)
    err = capsys.readouterr().err
    assert "tasks=5/5" in err and "frame/s" in err and "38/38" in err


def test_run_tasks_rejects_negative_retries():
    with pytest.raises(ConfigError, match="retries must be an integer >= 0"):
        run_tasks([], print, retries=-1)


def test_make_executor_scheduler_needs_dask():
    with pytest.raises(ConfigError, match="--scheduler needs --executor dask"):
        with make_executor("local", 1, "tcp://127.0.0.1:8786"):
            pass


def test_make_executor_unknown_kind():
    with pytest.raises(ConfigError, match="unknown executor 'ray'"):
        with make_executor("ray"):
            pass


@pytest.mark.dask
def test_make_executor_malformed_scheduler_address():
    with pytest.raises(ConfigError, match="must look like tcp://HOST:PORT"):
        with make_executor("dask", 1, "localhost:8786"):
            pass


@pytest.mark.dask
def test_make_executor_unreachable_scheduler_is_one_line(monkeypatch, odo_tree, tmp_path, capsys):
    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT", "1s")
    code = main(cli_args(odo_tree, tmp_path / "out", "--executor", "dask", "--scheduler",
                         "tcp://127.0.0.1:9"))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err[0]


def test_fault_hook_rejects_a_malformed_spec(monkeypatch):
    monkeypatch.setenv(FAULT_ENV, "three:")
    with pytest.raises(ConfigError, match="must be 'N:MARKER_PATH'"):
        executors._fault_hook()


def test_make_executor_dask_without_the_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if missing
    with pytest.raises(ConfigError, match=r"needs the \[dask\] extra"):
        with make_executor("dask", 1):
            pass


def test_build_called_again_by_a_spawned_worker_importing_the_script_says_what_to_do(
        odo_tree, odo_pipeline, tmp_path, monkeypatch):
    import multiprocessing

    # what a spawned worker looks like while it imports the caller's script (macOS, Windows)
    monkeypatch.setattr(multiprocessing.current_process(), "_inheriting", True, raising=False)
    with pytest.raises(ConfigError, match=r'build\(\) was called again by a worker process while '
                                          r'it imported your script: put the call under '
                                          r'`if __name__ == "__main__":`'):
        build(_config(odo_pipeline), odo_tree, tmp_path / "out")
    assert not (tmp_path / "out").exists()
