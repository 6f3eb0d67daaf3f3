"""The executors' one contract, on the local pool and on a local Ray (two CPUs, the session's
``ray_cluster``)."""

import os
import sys
import time
from pathlib import Path

import pytest

from flymimic.common.cli import UsageError
from flymimic.common.executors import Executor, _probe, check_executor, map_with_files


def _slow_abs(x: int) -> int:
    time.sleep(0.05 * (x % 3))  # jobs finish out of order
    return abs(x)


def _fail_on_negative(x: float) -> float:
    if x < 0:
        raise ValueError(f"negative job {x}")
    time.sleep(x)
    return x


def _write_files(job: int, folder: Path, inputs: dict[str, Path]) -> int:
    """A job that writes a file of its own (naming its input, as a run's config names its
    dataset), one in a shared subfolder, and reads an input."""
    data = inputs["data.txt"].read_text()
    (folder / "runs" / f"job-{job}").mkdir(parents=True)
    text = f"{data} {job * job} from {inputs['data.txt']}"
    (folder / "runs" / f"job-{job}" / "result.txt").write_text(text)
    (folder / "figures").mkdir()
    (folder / "figures" / f"{job}.bin").write_bytes(bytes(range(job + 1)))
    return job * job


def test_an_unreachable_cluster_is_one_line():
    """Ray itself retries such an address for minutes; the probe before it refuses it."""
    with pytest.raises(UsageError, match="^--ray-address: cannot reach Ray at '127.0.0.1:1'"):
        _probe("127.0.0.1:1")
    with pytest.raises(UsageError, match="cannot reach Ray at 'ray://127.0.0.1:1'"):
        _probe("ray://127.0.0.1:1")


@pytest.fixture(params=["local", pytest.param("ray", marks=pytest.mark.slow)])
def kind(request) -> str:
    """Each executor in turn (the module's Ray started for the second)."""
    if request.param == "ray":
        request.getfixturevalue("ray_cluster")
    return request.param


def test_results_come_back_in_job_order_and_each_job_is_reported_once(kind):
    seen: list[tuple[int, int]] = []
    jobs = [-5, 4, -3, 2, 1]
    out = Executor(kind, workers=2).map(_slow_abs, jobs, on_done=lambda i, r: seen.append((i, r)))
    assert out == [5, 4, 3, 2, 1]
    assert sorted(seen) == [(0, 5), (1, 4), (2, 3), (3, 2), (4, 1)]


def test_jobs_are_drawn_only_as_a_slot_frees(kind):
    """The next job is drawn after one finished and its on_done ran: never more than
    ``workers`` drawn ahead of the jobs done."""
    done: list[int] = []
    drawn_ahead: list[int] = []

    def jobs():
        for i in range(5):
            drawn_ahead.append(i - len(done))
            yield i

    Executor(kind, workers=2).map(_slow_abs, jobs(), on_done=lambda i, r: done.append(i))
    assert max(drawn_ahead) == 1  # the third job is drawn only once the first is done


def test_a_failing_job_raises_its_own_error_and_the_others_are_ended(kind):
    started = time.perf_counter()
    with pytest.raises(ValueError, match="negative job -1"):
        Executor(kind, workers=2).map(_fail_on_negative, [60, -1, 60])
    assert time.perf_counter() - started < 50  # the 60 s job was ended, not awaited


def test_a_job_asking_for_a_gpu_the_cluster_lacks_is_refused_not_left_waiting(ray_cluster):
    with pytest.raises(UsageError, match="asks for 1 GPU.* the Ray cluster has 0"):
        Executor("ray", gpus=1).map(abs, [1])


def test_the_cancelled_ray_tasks_give_their_cpus_back(ray_cluster):
    with pytest.raises(ValueError):
        Executor("ray", workers=2).map(_fail_on_negative, [-1, 600, 600])
    # a cancelled task's worker is killed and its CPU freed long before the job's 600 s end;
    # on a 2-core machine loaded by other jobs Ray took over 90 s to do so (now and then)
    for _ in range(2400):
        if ray_cluster.available_resources().get("CPU") == 2:
            break
        time.sleep(0.1)
    assert ray_cluster.available_resources().get("CPU") == 2


def test_files_written_on_a_worker_land_under_out(kind, tmp_path):
    (tmp_path / "data.txt").write_text("shared")
    out = tmp_path / kind
    results = map_with_files(
        Executor(kind, workers=2), _write_files, [1, 2, 3], out, {"data.txt": tmp_path / "data.txt"}
    )
    assert results == [1, 4, 9]
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert files == {
        **{
            f"runs/job-{j}/result.txt": f"shared {j * j} from {tmp_path / 'data.txt'}".encode()
            for j in (1, 2, 3)
        },
        **{f"figures/{j}.bin": bytes(range(j + 1)) for j in (1, 2, 3)},
    }


def test_local_and_ray_land_the_same_files(ray_cluster, tmp_path):
    (tmp_path / "data.txt").write_text("x")
    trees = []
    for kind in ("local", "ray"):
        out = tmp_path / kind
        map_with_files(
            Executor(kind, workers=2),
            _write_files,
            [0, 5],
            out,
            {"data.txt": tmp_path / "data.txt"},
        )
        trees.append({p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()})
    assert trees[0] == trees[1] and len(trees[0]) == 4


def _count_inputs(job: int, folder: Path, inputs: dict[str, Path]) -> list[str]:
    """What a job finds in its input folder (relative paths and contents)."""
    root = inputs["episodes"]
    return sorted(f"{p.relative_to(root)}={p.read_text()}" for p in root.rglob("*") if p.is_file())


def test_an_input_folder_reaches_each_job_whole(kind, tmp_path):
    (tmp_path / "episodes" / "a").mkdir(parents=True)
    (tmp_path / "episodes" / "a" / "0.txt").write_text("zero")
    (tmp_path / "episodes" / "1.txt").write_text("one")
    found = map_with_files(
        Executor(kind, workers=2),
        _count_inputs,
        [0, 1],
        tmp_path / "out",
        {"episodes": tmp_path / "episodes"},
    )
    assert found == [["1.txt=one", "a/0.txt=zero"]] * 2


def _write_or_fail(job: int, folder: Path, inputs: dict[str, Path]) -> int:
    if job < 0:
        raise ValueError("a failing job")
    return _write_files(job, folder, inputs)


def test_the_files_of_jobs_done_before_a_failure_are_kept(tmp_path):
    (tmp_path / "data.txt").write_text("x")
    with pytest.raises(ValueError, match="a failing job"):
        map_with_files(
            Executor("local", workers=1),
            _write_or_fail,
            [2, -1],
            tmp_path / "out",
            {"data.txt": tmp_path / "data.txt"},
        )
    assert (tmp_path / "out" / "runs" / "job-2" / "result.txt").read_text().startswith("x 4")


@pytest.mark.parametrize(
    ("kind", "address", "message"),
    [
        ("dask", None, "--executor: expected one of local, ray, got 'dask'"),
        ("local", "auto", "--ray-address needs --executor ray"),
        ("ray", "http://head", "--ray-address: expected auto, ray://HOST:PORT or HOST:PORT"),
        ("ray", "ray://head", "--ray-address: expected auto, ray://HOST:PORT or HOST:PORT"),
    ],
)
def test_a_bad_executor_or_address_is_one_line(kind, address, message):
    with pytest.raises(UsageError, match="^" + message.replace("(", r"\(")):
        check_executor(kind, address)


def test_ray_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(UsageError, match=r"pip install 'flymimic\[cluster\]'"):
        check_executor("ray", None)


# a driver that maps two long sleeps over a Ray it starts; each task writes its pid first
RAY_DRIVER = """
import os, sys, time
from pathlib import Path
from flymimic.common.executors import Executor

def sleep_after_pid(folder):
    Path(folder, str(os.getpid())).write_text("")
    time.sleep(600)

folders = [sys.argv[1]] * 2
Executor("ray", workers=2).map(sleep_after_pid, folders)
"""


@pytest.mark.slow  # starts a Ray of its own: CI runs it after the default suite
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process states from /proc")
def test_sigterm_to_a_ray_driver_ends_its_tasks(tmp_path):
    import signal
    import subprocess

    pytest.importorskip("ray")
    from tests.common.test_processes import _alive

    src = str(Path(__file__).parents[2] / "src")
    tests_root = str(Path(__file__).parents[2])
    path = os.pathsep.join([src, tests_root, os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    driver = subprocess.Popen([sys.executable, "-c", RAY_DRIVER, str(tmp_path)], env=env)
    try:
        for _ in range(1200):  # Ray's start and two workers: well under two minutes
            if len(list(tmp_path.iterdir())) == 2:
                break
            time.sleep(0.1)
        pids = [int(p.name) for p in tmp_path.iterdir()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        driver.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=120) != 0  # Ray's own SIGTERM handler makes it 1
        for _ in range(300):
            if not any(_alive(p) for p in pids):
                break
            time.sleep(0.1)
        assert not any(_alive(p) for p in pids)
    finally:
        driver.kill()


def _name_own_folder(job: int, folder: Path, inputs: dict[str, Path]) -> None:
    """A job writing a file that names a place in its own folder (a summary naming its run)."""
    (folder / f"summary-{job}.txt").write_text(f"run at {folder / 'runs' / str(job)}")


def test_a_file_naming_its_job_s_folder_names_where_it_lands(kind, tmp_path):
    out = tmp_path / "out"
    map_with_files(Executor(kind, workers=2), _name_own_folder, [0, 1], out)
    for job in (0, 1):
        assert (out / f"summary-{job}.txt").read_text() == f"run at {out / 'runs' / str(job)}"


def test_workers_are_sized_from_the_cpus_and_gpus_there_are():
    from flymimic.common.executors import available_cpus, sized_workers

    assert sized_workers(1.0, 0.0, {"CPU": 6.0}) == 6
    assert sized_workers(2.0, 0.0, {"CPU": 6.0, "GPU": 1.0}) == 3
    assert sized_workers(1.0, 1.0, {"CPU": 6.0, "GPU": 2.0}) == 2  # a GPU each: two GPUs
    assert sized_workers(4.0, 0.0, {"CPU": 2.0}) == 1  # at least one
    assert Executor("local", None).sized() == sized_workers() == available_cpus()
    assert Executor("local", 3).sized() == 3  # given: as given


def test_ray_workers_not_given_are_the_cluster_s_cpus(ray_cluster):
    """On the session's two-CPU Ray, None runs two jobs at once: the third job is drawn only
    once one of the first two is done."""
    done: list[int] = []
    drawn_ahead: list[int] = []

    def jobs():
        for i in range(4):
            drawn_ahead.append(i - len(done))
            yield i

    Executor("ray", None).map(_slow_abs, jobs(), on_done=lambda i, r: done.append(i))
    assert max(drawn_ahead) == 1
