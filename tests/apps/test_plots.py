"""petal.apps.plots draws what a figure can show (issue 25 item 14): a long run is reduced to the
minimum and maximum per bucket, so drawing costs the same at any length and a one-sample spike
stays visible; `petal simulate --npz` says the size and can thin or halve it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from petal.apps.cli import main
from petal.apps.plots import BUCKETS, PATH_POINTS, _path, drawn, write_all
from petal.simulation import simulate

from ..conftest import make_design

QUICK = {"t_final": 2.0, "dt": 1e-3, "initial": {"seed": 9, "box": [12.0, 12.0]}}


def test_a_long_series_is_drawn_from_its_bucket_extremes():
    t = np.linspace(1e-4, 20.0, 1_000_001)
    y = np.column_stack([np.sin(t), np.cos(3 * t)])
    y[123_457, 0] = 50.0                      # a one-sample spike
    y[900_001, 1] = -40.0
    for log in (False, True):
        tt, yy = drawn(t, y, log=log)
        assert len(tt) == len(yy) <= 2 * BUCKETS + 1 and yy.shape[1] == 2
        assert yy[:, 0].max() == 50.0 and yy[:, 1].min() == -40.0
        assert np.all(np.diff(tt) >= 0) and tt[0] == t[0] and tt[-1] == t[-1]
        assert yy.min() >= y.min() and yy.max() <= y.max()   # nothing drawn that was not there
    short = np.arange(10.0)
    assert drawn(short, short)[0] is short
    # log buckets keep the early decades: every sample of the first millisecond is drawn
    tt, _ = drawn(t, y, log=True)
    assert set(t[t < 1e-3]) <= set(tt)
    assert not set(t[t < 1e-3]) <= set(drawn(t, y)[0])     # linear buckets merge them


def test_a_path_keeps_its_ends():
    p = np.random.default_rng(0).normal(size=(123_457, 2))
    kept = _path(p)
    assert len(kept) <= PATH_POINTS + 1
    assert np.array_equal(kept[0], p[0]) and np.array_equal(kept[-1], p[-1])


@pytest.mark.parametrize("kind", ["nominal", "diverged", "one-sample"])
def test_figures_draw_without_warnings(tmp_path, kind):
    design = make_design([3, 3], simulation=QUICK)
    if kind == "diverged":
        design = make_design([3, 3], simulation={**QUICK, "control_period": 0.2})
    t_final = 1e-3 if kind == "one-sample" else None
    run = simulate(design, t_final=t_final)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = write_all(run, tmp_path)
    assert len(paths) == 4 and all(p.stat().st_size > 5_000 for p in paths)


def test_npz_is_sized_thinned_and_halved(tmp_path, capsys):
    path = make_design([3, 3], simulation=QUICK).save(tmp_path / "d.toml")
    full, thin, half = (tmp_path / f"{k}.npz" for k in ("full", "thin", "half"))
    assert main(["simulate", str(path), "--npz", str(full)]) == 0
    err = capsys.readouterr().err
    assert "writing 2,001 samples" in err and "MB" in err and "--record-every N" in err
    assert main(["simulate", str(path), "--quiet", "--npz", str(thin),
                 "--record-every", "10"]) == 0
    assert main(["simulate", str(path), "--quiet", "--npz", str(half), "--npz-float32"]) == 0
    a, b, c = (np.load(p) for p in (full, thin, half))
    assert len(a["t"]) == 2001 and len(b["t"]) == 201
    assert np.array_equal(a["X"][::10], b["X"])
    assert c["X"].dtype == np.float32 and c["t"].dtype == np.float64
    assert np.allclose(c["X"], a["X"], rtol=1e-6)
    assert half.stat().st_size < 0.55 * full.stat().st_size
    capsys.readouterr()
    assert main(["simulate", str(path), "--quiet", "--record-every", "0"]) == 2
    assert "--record-every: must be > 0" in capsys.readouterr().err
