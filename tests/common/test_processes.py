import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flymimic.common.processes import map_in_processes

# a parent that maps two long sleeps over two spawned workers and prints their pids once they run
PARENT = """
import multiprocessing, threading, time
from flymimic.common.processes import map_in_processes

def report():
    while len(multiprocessing.active_children()) < 2:
        time.sleep(0.05)
    print(" ".join(str(p.pid) for p in multiprocessing.active_children()), flush=True)

threading.Thread(target=report, daemon=True).start()
map_in_processes(time.sleep, [600, 600], 2)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"  # a zombie has ended; only its parent's wait is missing


def test_results_come_back_in_job_order_from_two_workers():
    assert map_in_processes(abs, [-3, 1, -2, 5], 2) == [3, 1, 2, 5]
    assert multiprocessing.active_children() == []


def test_an_error_in_one_job_ends_the_other_workers():
    with pytest.raises(ValueError, match="non-negative"):
        map_in_processes(time.sleep, [600, -1], 2)
    assert multiprocessing.active_children() == []  # the 600 s sleep was terminated, not awaited


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process states from /proc")
def test_sigterm_to_the_parent_ends_its_workers():
    src = str(Path(__file__).parents[2] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        for _ in range(200):  # the workers are terminated as the parent exits
            if not any(_alive(p) for p in pids):
                break
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids)
    finally:
        parent.kill()


def test_each_finished_job_is_reported_once_with_its_index_and_result():
    for workers in (1, 2):
        seen: list[tuple[int, int]] = []
        out = map_in_processes(
            abs, [-3, 1, -2], workers, on_done=lambda i, r, s=seen: s.append((i, r))
        )
        assert out == [3, 1, 2] and sorted(seen) == [(0, 3), (1, 1), (2, 2)]
