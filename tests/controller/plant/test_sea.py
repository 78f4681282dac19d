import pytest

from controller.errors import ConfigurationError
from controller.plant.parameters import SPRINGS, SpringParameters, spring_parameters
from controller.plant.sea import spring_deflection_rad, spring_energy_j, spring_torque_nm


def test_backlash_is_a_dead_zone() -> None:
    s = SPRINGS[3]
    for d in (-0.0044, -0.002, 0.0, 0.001, 0.0043):
        assert spring_torque_nm(d, s) == 0.0
    assert spring_torque_nm(0.0045, s) > 0.0
    assert spring_torque_nm(-0.0045, s) < 0.0


def test_stiffness_depends_on_direction() -> None:
    s = SPRINGS[1]
    d = 0.05
    assert spring_torque_nm(d, s) == pytest.approx(85.0 * (d - 0.0044))  # compression (CEP 2015 Table 2)
    assert spring_torque_nm(-d, s) == pytest.approx(-82.0 * (d - 0.0044))  # extension


def test_slope_outside_the_backlash_is_the_table_stiffness() -> None:
    for n, (ext, comp) in {1: (82, 85), 2: (92, 96), 3: (103, 106)}.items():
        s = spring_parameters(n)
        h = 1e-4
        assert (spring_torque_nm(0.03 + h, s) - spring_torque_nm(0.03, s)) / h == pytest.approx(comp)
        assert (spring_torque_nm(-0.03, s) - spring_torque_nm(-0.03 - h, s)) / h == pytest.approx(ext)


def test_energy_is_the_integral_of_torque() -> None:
    s = SPRINGS[2]
    d_end = 0.06
    n = 20000
    work = sum(spring_torque_nm((i + 0.5) * d_end / n, s) * d_end / n for i in range(n))
    assert spring_energy_j(d_end, s) == pytest.approx(work, rel=1e-6)
    assert spring_energy_j(0.004, s) == 0.0


def test_deflection_removes_the_play() -> None:
    assert spring_deflection_rad(0.01, 0.0044) == pytest.approx(0.0056)
    assert spring_deflection_rad(-0.01, 0.0044) == pytest.approx(-0.0056)


def test_bad_spring_refused() -> None:
    with pytest.raises(ConfigurationError, match="spring=4"):
        spring_parameters(4)
    with pytest.raises(ConfigurationError, match="stiffness_extension_nm_per_rad"):
        SpringParameters(1, float("nan"), 85.0)
    with pytest.raises(ConfigurationError, match="backlash_rad"):
        SpringParameters(1, 82.0, 85.0, backlash_rad=-0.1)
