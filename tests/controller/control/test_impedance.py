import math

import pytest

from controller.control.impedance import ImpedanceParameters, impedance_torque_nm, validate_impedance
from controller.errors import CommandRejected


def test_eq_17() -> None:
    assert impedance_torque_nm(100.0, 5.0, 0.3, 0.2, 1.0, 0.5) == pytest.approx(100 * 0.1 + 5 * 0.5)
    assert impedance_torque_nm(0.0, 0.0, 1.0, 0.0, 1.0, 0.0) == 0.0
    # Knee flexed past the reference: the spring extends it (negative torque).
    assert impedance_torque_nm(25.0, 0.0, 0.1, 0.3, 0.0, 0.0) < 0.0


def test_limits_name_the_field() -> None:
    ImpedanceParameters(100.0, 0.0)
    with pytest.raises(CommandRejected, match=r"stiffness_nm_per_rad=250.0: must lie in \[0, 150.0\]") as e:
        validate_impedance(250.0, 0.0)
    assert e.value.field == "stiffness_nm_per_rad"
    with pytest.raises(CommandRejected) as e2:
        ImpedanceParameters(10.0, math.nan)
    assert e2.value.field == "damping_nm_s_per_rad"
