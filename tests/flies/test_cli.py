from __future__ import annotations

import argparse

from PIL import Image

from flymimic.flies.cli import register
from flymimic.flies.dataset import read_meta, read_windows
from flymimic.flies.formats import Tracks, write_flytracker, write_trx
from flymimic.flies.simulate import simulate


def _run(*argv: str) -> int:
    p = argparse.ArgumentParser()
    register(p.add_subparsers(dest="command"))
    args = p.parse_args(["flies", *argv])
    return args.run(args)


def test_simulate_then_show_writes_a_dataset_and_a_picture(tmp_path):
    out = tmp_path / "d.h5"
    assert _run("simulate", "--arenas", "3", "--steps", "220", "--seed", "2", "--out", str(out)) == 0
    assert read_meta(out)["seed"] == 2
    w, _, _ = read_windows(out, "train")
    assert w.shape[1:] == (200, 160)
    # refuses to overwrite
    assert _run("simulate", "--arenas", "1", "--steps", "5", "--seed", "2", "--out", str(out)) == 2
    png = tmp_path / "d.png"
    assert _run("show", str(out), "--png", str(png)) == 0
    assert Image.open(png).size[0] > 300


def test_import_reads_both_formats_and_reports_bad_files(tmp_path, capsys):
    from flymimic.flies import Arena

    rec = simulate(n_arenas=2, n_steps=250, seed=0)
    a = tmp_path / "a-track.mat"
    write_flytracker(a, Tracks(rec.state[0], Arena(), "s"), 300.0, 200.0, tmp_path / "a-calibration.mat")
    b = tmp_path / "trx.mat"
    write_trx(b, Tracks(rec.state[1], Arena(), "s"), 300.0, 200.0, v73=True)
    out = tmp_path / "real.h5"
    assert _run("import", str(a), str(b), "--out", str(out)) == 0
    meta = read_meta(out)
    assert meta["source"] == "import" and len(meta["files"]) == 2
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"nope")
    assert _run("import", str(bad), "--out", str(tmp_path / "x.h5")) == 2
    assert "bad.mat" in capsys.readouterr().out
