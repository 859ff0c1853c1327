"""petal.codegen.numpy_eval evaluates CasADi functions over many samples with the same bits as
CasADi, and the long post-processing phases are announced on stderr unless --quiet."""

import casadi as ca
import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.codegen import numpy_eval as sampled
from petal.codegen.numpy_eval import evaluate
from petal.codegen.options import NumpyOptions

from ..conftest import make_design


@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "sarkar-kar-3x3-avoid"])
def test_same_bits_as_casadi_map(preset):
    design = petal.load(preset)
    n, T = design.n_robots, 700
    rng = np.random.default_rng(4)
    args = (np.linspace(0, 9, T), rng.normal(size=(T, 2 * n)) * 6, rng.normal(size=(T, 2 * n)),
            rng.uniform(-3, 3, (T, n)), rng.normal(size=(T, n)))
    for f, ins in ((design.symbolic.surfaces, args[:3]), (design.symbolic.virtual_input, args)):
        got = evaluate(f, *ins, options=NumpyOptions(chunk=256))   # several chunks, one short
        ref = f.map(T)(*[np.reshape(v, (T, -1)).T for v in ins])
        ref = ref if isinstance(ref, tuple | list) else [ref]
        assert len(got) == f.n_out()
        for r, g in zip(ref, got, strict=True):
            assert np.array_equal(np.array(ca.densify(r)).T, g)


def test_casadi_fallback_and_output_selection(monkeypatch):
    design = make_design([2, 3], potential={"b": 3.0, "c": 2.0})
    n, T = design.n_robots, 300
    rng = np.random.default_rng(5)
    ins = (np.linspace(0, 3, T), rng.normal(size=(T, 2 * n)), rng.normal(size=(T, 2 * n)))
    fast = evaluate(design.symbolic.surfaces, *ins, outputs=(2, 7),
                    options=NumpyOptions(chunk=128))
    monkeypatch.setattr(sampled, "_supported", lambda program: False)
    slow = evaluate(design.symbolic.surfaces, *ins, outputs=(2, 7),
                    options=NumpyOptions(chunk=128))
    assert [a.shape for a in fast] == [(T, 2 * n)] * 2
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow, strict=True))


def test_phase_lines_and_quiet(capsys):
    assert main(["verify", "sarkar-kar-3x3", "--t-final", "0.2", "--backend", "casadi"]) in (0, 1)
    err = capsys.readouterr().err
    assert "simulate sarkar-kar-3x3: sliding surfaces at 2001 samples …" in err
    assert "verify sarkar-kar-3x3: reaching, settling, torques, distances …" in err
    assert main(["verify", "sarkar-kar-3x3", "--t-final", "0.2", "--quiet"]) in (0, 1)
    quiet = capsys.readouterr().err
    assert "…" not in quiet and "%" not in quiet   # at most the FAILED line
