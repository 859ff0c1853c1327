"""Shared fixtures and independent (plain numpy) formulas of the robot model, eq. (1)."""

from __future__ import annotations

import types

import numpy as np
import pytest

import petal
from petal.design import from_dict


def numpy_A(theta, omega):
    s, c = np.sin(theta), np.cos(theta)
    return omega * np.array([[-s * c, -s * s], [c * c, s * c]])


def numpy_B(p, theta):
    s, c = np.sin(theta), np.cos(theta)
    J = p.inertia - p.mass * p.offset**2
    a, b = 1 / (p.mass * p.wheel_radius), p.offset * p.axle / (J * p.wheel_radius)
    return np.array([[a * c - b * s, a * c + b * s], [a * s + b * c, a * s - b * c]])


def numpy_C(p, theta, omega):
    return -p.offset * omega**2 * np.array([np.cos(theta), np.sin(theta)])


def plant_acceleration(design, X, Xdot, theta, thetadot, U):
    """Ẍ of eq. (1) for all robots, from plain numpy formulas."""
    out = np.zeros(2 * design.n_robots)
    for i, p in enumerate(design.robots):
        sl = slice(2 * i, 2 * i + 2)
        out[sl] = (numpy_A(theta[i], thetadot[i]) @ Xdot[sl] + numpy_B(p, theta[i]) @ U[sl]
                   + numpy_C(p, theta[i], thetadot[i]))
    return out


def make_design(groups, basis=None, seed=0, **sections):
    """A design built in code; ``basis`` random unless given."""
    from petal.model.topology import build_topology

    n = build_topology(groups).n_robots
    rng = np.random.default_rng(seed)
    data = {"name": "test-design", "topology": {"groups": groups},
            "formation": {"basis": (rng.normal(size=(n, 2)) * 8).tolist()
                          if basis is None else basis},
            "trajectory": {"centroid": ["0.5*t", "3*sin(0.2*t)"]}}
    for key, value in sections.items():
        data[key] = value
    return from_dict(data)


def random_state(n, rng, scale=10.0):
    return (rng.normal(size=2 * n) * scale, rng.normal(size=2 * n), rng.uniform(-np.pi, np.pi, n),
            rng.normal(size=n))


@pytest.fixture(scope="session")
def paper():
    return petal.load("sarkar-kar-3x3")


@pytest.fixture(scope="session")
def flower():
    """The petal formation with its potential switched off (the law's identities without
    F_pot)."""
    return petal.load("petal-flower").replace_source("potential", enabled=False)


@pytest.fixture(scope="session")
def toolchain():
    """The ARM toolchain and QEMU; outside CI a missing toolchain skips, in CI (CI=true) it
    fails: the embedded tests must run there."""
    import os

    from petal.errors import ToolchainError
    from petal.target import find_toolchain

    try:
        return find_toolchain()
    except ToolchainError as exc:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"CI=true but the embedded toolchain is missing: {exc}")
        pytest.skip(f"embedded toolchain missing: {exc}")


@pytest.fixture(scope="session")
def cmake():
    """The cmake executable; outside CI a missing one skips, in CI (CI=true) it fails."""
    import os
    import shutil

    found = shutil.which("cmake")
    if found is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("CI=true but cmake is missing (.ci/run installs it)")
        pytest.skip("cmake missing")
    return found


def _is_petal(target) -> bool:
    """Whether a monkeypatch target (a dotted name, a module, a class or an instance) is
    Petal's."""
    if isinstance(target, str):
        name = target
    elif isinstance(target, types.ModuleType):
        name = target.__name__
    else:
        name = getattr(target if isinstance(target, type) else type(target), "__module__", "")
    return name == "petal" or name.startswith("petal.")


@pytest.fixture(autouse=True)
def _patched_petal_builds_by_content(monkeypatch):
    """A test that patches Petal in memory (a seeded fault, a stand-in) builds by content: the
    design key (petal.codegen.build_key) knows Petal's files, not what a process changes in
    them, so a patched law must not load the library the unpatched code built. Patching the
    key's module itself (its KEYED switch) does not count. Only this fixture's patches are
    seen: a test patching Petal through a ``MonkeyPatch.context()`` of its own, before a
    build, sets ``build_key.KEYED`` off itself."""
    from petal.codegen import build_key

    setattr_, delattr_ = monkeypatch.setattr, monkeypatch.delattr

    def content_only(target) -> None:
        if _is_petal(target) and target is not build_key:
            setattr_(build_key, "KEYED", False)

    def patched_setattr(target, *args, **kwargs):
        content_only(target)
        return setattr_(target, *args, **kwargs)

    def patched_delattr(target, *args, **kwargs):
        content_only(target)
        return delattr_(target, *args, **kwargs)

    monkeypatch.setattr = patched_setattr
    monkeypatch.delattr = patched_delattr
    yield
