"""Φ_M: the paper's printed Jacobi vectors, inverses, custom rows, deeper trees."""

import numpy as np
import pytest

from petal.errors import DesignError
from petal.model.cbt import build_cbt
from petal.model.topology import build_topology

from ..conftest import make_design


def test_paper_jacobi_vectors(paper):
    rng = np.random.default_rng(1)
    X = rng.normal(size=18) * 10
    p = X.reshape(9, 2)
    mu = [p[3 * i:3 * i + 3].mean(axis=0) for i in range(3)]
    printed = []
    for g in range(3):
        p1, p2, p3 = p[3 * g:3 * g + 3]
        printed += [(p2 - p1) / np.sqrt(2), p3 - (p1 + p2) / 2]
    # The paper prints z_r1 = (μ1 − μ2)/√2; Petal's convention is "later minus earlier".
    printed += [-(mu[0] - mu[1]) / np.sqrt(2), mu[2] - (mu[0] + mu[1]) / 2, p.mean(axis=0)]
    assert np.allclose(paper.cbt.apply(X), np.concatenate(printed), atol=1e-12)
    # Z_d = Φ_M ξ: the desired shape vectors of the basis (equilateral triangles, a = 20, b = 7)
    zd = paper.cbt.apply(paper.basis.reshape(-1))
    assert np.allclose(zd[0:2], [-7 / np.sqrt(2), 0]) and np.allclose(zd[2:4], [0, 7 * 3**.5 / 2])
    assert np.allclose(zd[12:14], [-20 / np.sqrt(2), 0])
    assert np.allclose(zd[14:16], [0, 20 * 3**.5 / 2]) and np.allclose(zd[16:18], 0)


@pytest.mark.parametrize("groups", [[3, 3, 3], [2, 5, 1, 4], [[3, 3], [4, 4, 4]],
                                    [[[2, 3], [1]], [[4], [2, 2]]], [7]])
@pytest.mark.parametrize("kind", ["jacobi", "jacobi-paper"])
def test_inverse_and_dense_agree(groups, kind):
    topo = build_topology(groups)
    cbt = build_cbt(topo, kind)
    n = topo.n_robots
    X = np.random.default_rng(2).normal(size=(5, 2 * n))
    Z = cbt.apply(X)
    assert np.allclose(Z, X @ cbt.matrix().T)
    assert np.allclose(cbt.apply_inverse(Z), X)
    assert np.allclose(cbt.inverse_coefficients() @ cbt.coefficients(), np.eye(n))
    # the last block is the team centroid, whatever the group sizes
    assert np.allclose(Z[:, -2:], X.reshape(5, n, 2).mean(axis=1))
    # shape rows are translation invariant
    assert np.allclose(cbt.coefficients()[:-1].sum(axis=1), 0)
    # the blocked row sums of |Φ⁻¹| over a column range, against the dense inverse
    inverse = np.abs(cbt.inverse_coefficients())
    for start, stop in ((0, n), (1, n - 1), (n - 1, n)):
        np.testing.assert_allclose(cbt.inverse_abs_row_sums(start, stop, block=2),
                                   inverse[:, start:stop].sum(axis=1), rtol=1e-13, atol=1e-15)


def test_normalized_jacobi_is_orthogonal_for_a_single_group():
    cbt = build_cbt(build_topology([5]), "jacobi")
    shape = cbt.coefficients()[:-1]
    assert np.allclose(shape @ shape.T, np.eye(4))


def test_levels_deepest_first():
    topo = build_topology([[3, 3], [4, 4, 4]])
    assert [lv.name for lv in topo.levels] == ["intra", "inter-d1", "inter", "centroid"]
    assert [lv.size for lv in topo.levels] == [2 + 2 + 3 + 3 + 3, 1 + 2, 1, 1]
    assert sum(lv.size for lv in topo.levels) == topo.n_robots


def test_custom_rows_validated():
    topo = build_topology([3, 3])
    ok = build_cbt(topo, "custom", {"1": [[1, -1, 0], [1, 1, -2]], "root": [[1, -1]]})
    assert ok.condition_number() > 1
    with pytest.raises(DesignError, match=r"custom\.1: row 2 sums to"):
        build_cbt(topo, "custom", {"1": [[1, -1, 0], [1, 1, -1]]})
    with pytest.raises(DesignError, match="singular"):
        build_cbt(topo, "custom", {"2": [[1, -1, 0], [2, -2, 0]]})
    with pytest.raises(DesignError, match="no such group node"):
        build_cbt(topo, "custom", {"9": [[1, -1]]})
    with pytest.raises(DesignError, match="expected 2 rows of 3"):
        build_cbt(topo, "custom", {"1": [[1, -1]]})


def test_mixed_depth_refused():
    with pytest.raises(DesignError, match="different depths"):
        build_topology([3, [2, 2]])


def test_apply_is_linear_cost():
    # level-by-level application: the symbolic graph of Φ_M X grows linearly with n
    import casadi as ca

    counts = []
    for n_groups in (10, 100):
        d = make_design([4] * n_groups)
        X = ca.SX.sym("X", 2 * d.n_robots)
        z = ca.vertcat(*d.cbt.forward([X[2 * i:2 * i + 2] for i in range(d.n_robots)]))
        counts.append(ca.Function("f", [X], [z]).n_instructions())
    assert counts[1] / counts[0] < 11
