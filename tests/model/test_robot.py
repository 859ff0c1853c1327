import casadi as ca
import numpy as np
import pytest

from petal.errors import DesignError
from petal.model import robot as rb
from petal.model.robot import RobotParams

from ..conftest import numpy_B


@pytest.mark.parametrize("theta", np.linspace(-3, 3, 7))
def test_closed_form_inverse_and_determinant(theta):
    p = RobotParams(mass=3.0, inertia=0.7, offset=-0.2, axle=0.4, wheel_radius=0.06)
    B = numpy_B(p, theta)
    Binv = np.array(ca.DM(rb.input_matrix_inverse(p, theta)))
    assert np.allclose(Binv @ B, np.eye(2), atol=1e-12)
    assert np.array(ca.DM(rb.input_matrix(p, theta))) == pytest.approx(B)
    assert np.linalg.det(B) == pytest.approx(-2 * p.offset * p.axle / (p.mass * p.J *
                                                                       p.wheel_radius**2))


@pytest.mark.parametrize("change, fragment", [
    ({"offset": 0.0}, "offset d must be non-zero"), ({"inertia": 0.01}, "J = I − m d²"),
    ({"mass": -1.0}, "mass must be > 0"), ({"wheel_radius": 0.0}, "wheel_radius must be > 0"),
    ({"axle": -0.3}, "axle must be > 0"), ({"mass": float("nan")}, "finite"),
])
def test_validation(change, fragment):
    with pytest.raises(DesignError, match=fragment):
        RobotParams(**change).validate("robot 3")
