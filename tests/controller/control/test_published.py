import numpy as np
import pytest

from controller.control.published import (
    PUBLISHED_K,
    MixedSensitivityWeights,
    actuator_model,
    fixed_load_plant,
    spring,
)
from controller.errors import ConfigurationError


def test_table_2_springs() -> None:
    assert [spring(n).stiffness_model_nm_per_rad for n in (1, 2, 3)] == [84.0, 94.0, 105.0]
    for n in (1, 2, 3):
        s = spring(n)
        # CEP 2015 sec. 3.1: compression (positive deflection) is the stiffer side.
        assert s.stiffness_compression_nm_per_rad > s.stiffness_extension_nm_per_rad
    with pytest.raises(ConfigurationError, match="spring=4"):
        spring(4)


def test_eq_14_plant_coefficients() -> None:
    num, den = fixed_load_plant(105.0)
    # N k_s k_t k_p / J = 150*105*0.03*11.9/0.47
    assert num[0] == pytest.approx(150 * 105 * 0.03 * 11.9 / 0.47)
    assert num[1] == pytest.approx(150 * 105 * 0.03 * 1.19 / 0.47)
    assert den[1] == pytest.approx((60 + 0.03 * 11.9 * 150**2) / 0.47)
    assert den[2] == pytest.approx((105 + 0.03 * 1.19 * 150**2) / 0.47)
    assert den[3] == 0.0  # the pure integrator of eq. 14
    m = actuator_model(3)
    assert np.allclose(m.fixed_load_plant()[1], den)


def test_published_k_and_weights() -> None:
    assert PUBLISHED_K.num == (4420.0, 4.42e8, 3.7e8)
    assert PUBLISHED_K.den == (1.0, 1920.0, 1.34e6, 9.373e5)
    w = MixedSensitivityWeights()
    num, den = w.we()
    # |W_e(0)| = (1/M_s)/e_s and |W_e(inf)| = 1/M_s
    ms = 10 ** (29 / 20)
    assert num[1] / den[1] == pytest.approx(1 / (ms * 0.0012))
    assert num[0] == pytest.approx(1 / ms)
    _numu, denu = w.wu()
    assert denu[1] == pytest.approx(600 / 0.01)
