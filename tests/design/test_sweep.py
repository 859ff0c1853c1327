"""The [sweep] section: distributions, defaults and one-line validation errors."""

import tomllib

import numpy as np
import pytest

from petal.design.sweep import (
    DEFAULT_BATCH,
    MAX_BATCH,
    MAX_RUNS,
    SWEEP_SCHEMA,
    Choice,
    Grid,
    Normal,
    SweepSpec,
    Uniform,
    parse_sweep,
)
from petal.errors import DesignError

from ..sweeps.fakes import is_design_key, make_design

SOURCE = make_design().source


def parse(table, source=SOURCE):
    return parse_sweep(table, source, is_design_key)


def test_defaults_and_schema_agree():
    spec = parse({})
    assert spec == SweepSpec()
    assert spec.batch == DEFAULT_BATCH == SWEEP_SCHEMA["batch"][1]
    assert spec.runs == SWEEP_SCHEMA["runs"][1] and spec.seed == SWEEP_SCHEMA["seed"][1]
    assert set(SWEEP_SCHEMA) == {"runs", "seed", "batch", "vary", "require", "start"}
    assert spec.start == SWEEP_SCHEMA["start"][1] == "random"
    for kind, _default, unit, doc in SWEEP_SCHEMA.values():
        assert isinstance(kind, str) and isinstance(unit, str) and doc


def test_every_distribution_from_toml():
    text = """
    [sweep]
    runs = 40
    seed = 3
    batch = 7
    vary.gains.delta = { uniform = [0.5, 1.5] }
    vary."simulation.control_period" = [0.001, 0.002, 0.005]
    vary.gains.switching = { choice = ["sign", "sat"] }
    vary.plant.mass = { normal = [0.0, 0.05] }
    require.heading = 0.2
    require."levels.intra.reached" = 0.01
    """
    spec = parse(tomllib.loads(text)["sweep"])
    assert (spec.runs, spec.seed, spec.batch) == (40, 3, 7)
    assert dict(spec.vary) == {"gains.delta": Uniform(0.5, 1.5),
                               "simulation.control_period": Grid((0.001, 0.002, 0.005)),
                               "gains.switching": Choice(("sign", "sat")),
                               "plant.mass": Normal(0.0, 0.05)}
    assert [k for k, _ in spec.vary] == sorted(k for k, _ in spec.vary)
    assert spec.design_keys == ("gains.delta", "gains.switching", "simulation.control_period")
    assert spec.plant_keys == ("plant.mass",)
    assert dict(spec.require) == {"heading": 0.2, "levels.intra.reached": 0.01}
    again = parse(spec.to_source())
    assert again == spec


def test_grid_keeps_ints_and_mixed_numbers_become_floats():
    spec = parse({"vary": {"gains.delta": [1, 2, 3], "gains.lambda": {"choice": [1, 2.5]}}})
    assert spec.distribution("gains.delta") == Grid((1, 2, 3))
    values = spec.distribution("gains.lambda").values
    assert values == (1.0, 2.5) and all(isinstance(v, float) for v in values)
    assert [spec.distribution("gains.delta").at(i) for i in range(5)] == [1, 2, 3, 1, 2]


def test_draws_follow_their_distribution():
    rng = np.random.default_rng(1)
    u = Uniform(2.0, 3.0).draw(rng, 20000)
    assert u.min() >= 2.0 and u.max() < 3.0 and abs(u.mean() - 2.5) < 0.01
    g = Normal(1.0, 0.5).draw(rng, 20000)
    assert abs(g.mean() - 1.0) < 0.02 and abs(g.std() - 0.5) < 0.02
    c = Choice(("a", "b", "c")).draw(rng, 3000)
    assert {c.count(x) for x in "abc"} <= set(range(900, 1100))


@pytest.mark.parametrize("table, message", [
    ({"runz": 3}, "sweep.runz: unknown key"),
    ({"runs": 0}, "sweep.runs: expected an integer in 1..1_000_000, got 0"),
    ({"runs": MAX_RUNS + 1}, "sweep.runs: expected an integer in 1..1_000_000"),
    ({"runs": True}, "sweep.runs: expected an integer"),
    ({"batch": MAX_BATCH + 1}, "sweep.batch: expected an integer in 1..10_000"),
    ({"seed": -1}, "sweep.seed: expected a non-negative integer"),
    ({"vary": {"gains.delat": {"uniform": [0, 1]}}}, "sweep.vary.gains.delat: unknown design key"),
    ({"vary": {"gains": {"delta": {"uniform": [2, 1]}}}},
     "sweep.vary.gains.delta.uniform: expected [lo, hi] with lo ≤ hi, got [2, 1]"),
    ({"vary": {"gains.delta": {"uniform": [1]}}}, "sweep.vary.gains.delta.uniform: expected [lo"),
    ({"vary": {"gains.delta": {"uniform": [0, float("nan")]}}},
     "sweep.vary.gains.delta.uniform: expected a finite number"),
    ({"vary": {"gains.delta": {"normal": [1, -0.1]}}},
     "sweep.vary.gains.delta.normal: expected [mean, std] with std ≥ 0"),
    ({"vary": {"gains.delta": {"gauss": [1, 0.1]}}},
     "sweep.vary.gains.delta.gauss: unknown distribution (known: uniform, normal, choice)"),
    ({"vary": {"gains.delta": {"uniform": [0, 1], "normal": [0, 1]}}},
     "sweep.vary.gains.delta: give one of uniform, normal, choice, not uniform and normal"),
    ({"vary": {"gains.delta": {"uniform": [0, 1], "spread": 2}}},
     "sweep.vary.gains.delta.spread: unknown distribution"),
    ({"vary": {"gains.delta": {"choice": []}}}, "sweep.vary.gains.delta.choice: expected a "
                                                "non-empty list"),
    ({"vary": {"gains.delta": [1, "a"]}}, "sweep.vary.gains.delta: expected a non-empty list"),
    ({"vary": {"gains.delta": 3}}, "sweep.vary.gains.delta: expected {uniform = [lo, hi]}"),
    ({"vary": {"plant.masss": [0.1]}}, "sweep.vary.plant.masss: unknown plant parameter"),
    ({"vary": {"plant.mass": {"uniform": [-1.0, 0.1]}}},
     "sweep.vary.plant.mass.uniform: a relative error must be > -1"),
    ({"vary": {"plant.mass": {"choice": ["heavy"]}}},
     "sweep.vary.plant.mass.choice: expected a non-empty list of numbers"),
    ({"vary": {"plant.mass": {"gauss": [0, 1]}}}, "sweep.vary.plant.mass.gauss: unknown "
                                                  "distribution"),
    ({"vary": {"simulation.initial.seed": [1, 2]}},
     "sweep.vary.simulation.initial.seed: the initial state is drawn per run"),
    ({"vary": {"sweep.runs": [1, 2]}}, "sweep.vary.sweep.runs: the sweep's own keys"),
    ({"vary": {"gains": {}}}, "sweep.vary.gains: empty table"),
    ({"vary": {"gains.delta": [1.0], "gains": {"delta": [2.0]}}},
     "sweep.vary.gains.delta: given twice"),
    ({"vary": {"gains.delta": {"uniform": [True, 2]}}}, "expected a finite number, got True"),
    ({"require": {"heading": 1.5}}, "sweep.require.heading: expected a failure rate in [0, 1]"),
    ({"require": {"heading": "low"}}, "sweep.require.heading: expected a finite number"),
    ({"require": {"bad name<": 0.1}}, "sweep.require.bad name<: not a check name"),
    ({"vary": []}, "sweep.vary: expected a table"),
])
def test_validation_errors_are_one_line_and_name_the_key(table, message):
    with pytest.raises(DesignError) as info:
        parse(table)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_only_scalar_keys_can_vary():
    source = make_design(box=(10.0, 10.0)).source
    source["gains"]["lambda"] = [1.0, 2.0]
    with pytest.raises(DesignError, match=r"^sweep.vary.gains.lambda: not a scalar key \(its "
                                          r"value in the design is a list\)$"):
        parse({"vary": {"gains.lambda": [1.0]}}, source)
    with pytest.raises(DesignError, match="sweep.vary.simulation.initial.box: the initial"):
        parse({"vary": {"simulation.initial.box": [1.0]}}, source)
    parse({"vary": {"gains.delta": [1.0]}}, source)   # a scalar there: fine


def test_a_bad_start_names_its_key():
    with pytest.raises(DesignError, match=r"^sweep\.start: ") as err:
        parse({"start": "fixed"})
    assert "\n" not in str(err.value)
    assert parse({"start": "design"}).start == "design"
