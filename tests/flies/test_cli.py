from __future__ import annotations

import pytest
from PIL import Image

from flymimic.cli import main
from flymimic.flies.data.dataset import read_meta, read_windows
from flymimic.flies.data.formats import Tracks, write_flytracker, write_trx
from flymimic.flies.reference.simulate import simulate
from tests.cli_errors import assert_one_line_error


def _run(*argv: str) -> int:
    return main(["flies", *argv])


@pytest.mark.slow
def test_simulate_then_show_writes_a_dataset_and_a_picture(tmp_path, capsys):
    out = tmp_path / "d.h5"
    assert (
        _run("simulate", "--arenas", "3", "--steps", "220", "--seed", "2", "--out", str(out)) == 0
    )
    assert read_meta(out)["seed"] == 2
    w, _, _ = read_windows(out, "train")
    assert w.shape[1:] == (200, 160)
    # refuses to overwrite
    capsys.readouterr()
    assert _run("simulate", "--arenas", "1", "--steps", "5", "--seed", "2", "--out", str(out)) == 2
    assert_one_line_error(capsys, "flymimic flies simulate", f"{out} exists; choose another --out")
    png = tmp_path / "d.png"
    assert _run("show", str(out), "--png", str(png)) == 0
    assert Image.open(png).size[0] > 300


def test_import_reads_both_formats_and_reports_bad_files(tmp_path, capsys):
    from flymimic.flies.world.arena import Arena

    rec = simulate(n_arenas=2, n_steps=250, seed=0)
    a = tmp_path / "a-track.mat"
    write_flytracker(
        a, Tracks(rec.state[0], Arena(), "s"), 300.0, 200.0, tmp_path / "a-calibration.mat"
    )
    b = tmp_path / "trx.mat"
    write_trx(b, Tracks(rec.state[1], Arena(), "s"), 300.0, 200.0, v73=True)
    out = tmp_path / "real.h5"
    assert _run("import", str(a), str(b), "--out", str(out)) == 0
    meta = read_meta(out)
    assert meta["source"] == "import" and len(meta["files"]) == 2
    capsys.readouterr()
    assert _run("import", str(a), "--min-length", "1000", "--out", str(tmp_path / "y.h5")) == 2
    line = capsys.readouterr().err.rpartition("\r")[2]
    assert (
        "no stretch of --min-length frames survived" in line
        and "a-track.mat: frames 251, bad frames 0" in line
    )
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"nope")
    capsys.readouterr()
    assert _run("import", str(bad), "--out", str(tmp_path / "x.h5")) == 2
    out, err = capsys.readouterr()
    # the cleared progress bar ends in a carriage return; then the error's one line
    line = err.rpartition("\r")[2]
    assert line.count("\n") == 1 and err.endswith(line)
    assert line.startswith("flymimic flies import: error: ") and "bad.mat" in line
    assert "Traceback" not in err and "bad.mat" not in out


def _facing_wall_sequence():
    """Fly 1 10 px from the wall of a 65 px dish, facing it; fly 2 on its left."""
    import numpy as np

    from flymimic.flies.data.dataset import Sequence
    from flymimic.flies.world.arena import Arena
    from flymimic.flies.world.perception import perceive
    from tests.flies.fly_states import make_state

    state = make_state([dict(x=55.0, y=0.0, ori=0.0), dict(x=45.0, y=40.0, ori=1.0)])
    x = perceive(state, Arena(radius=65.0)).numpy()[0][:, None]  # [F, 1, 151]
    s = state.stack().numpy()[0][:, None].repeat(2, axis=1)  # [F, 2, 9]
    seq = Sequence(s, x, np.zeros((2, 1, 9)), np.zeros((2, 1), bool), 0)
    return seq, {"arena_radius": 65.0, "vision": "inverse", "units": "px"}


def test_show_draws_wall_bars_as_long_as_the_values():
    import math

    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flymimic.flies.eval.show import figure, slice_angles

    seq, meta = _facing_wall_sequence()
    wall = seq.perception[0, 0, :72]
    assert wall[35] / wall[0] > 10  # 10 px ahead, 120 px behind
    fig = figure(seq, meta, 0)
    try:
        pax = fig.axes[1]
        bars = [p for p in pax.patches if p.get_gid() == "wall"]
        assert len(bars) == 72
        centres = np.array([b.get_x() + b.get_width() / 2 for b in bars])
        np.testing.assert_allclose(centres, slice_angles())
        heights = np.array([b.get_height() for b in bars])
        assert all(b.get_y() == 0.0 for b in bars)  # from the fly, no offset baseline
        np.testing.assert_allclose(heights, wall / wall.max())
        # what the eye sees: wall-bar pixels along the heading ray vs the opposite ray
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
        H = img.shape[0]
        cx, cy = pax.transData.transform((0.0, 0.0))
        r1 = pax.transData.transform((0.0, 1.0))[1] - cy  # pixels of radius 1

        def extent(theta: float) -> float:
            rs = np.arange(0.12, 1.05, 0.01)
            px = np.round(cx - r1 * rs * np.sin(theta)).astype(int)  # theta 0 = up, ccw
            py = np.round(H - 1 - (cy + r1 * rs * np.cos(theta))).astype(int)
            col = img[py, px]
            filled = (col.max(axis=1) < 235) & (np.ptp(col, axis=1) < 30)  # grey, not white
            return rs[filled].max() if filled.any() else 0.0

        ahead, behind = extent(math.radians(5)), extent(math.radians(185))
        assert ahead > 0.9 and behind < 0.2, (ahead, behind)
    finally:
        plt.close(fig)
