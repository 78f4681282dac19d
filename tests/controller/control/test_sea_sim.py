"""The test SEA reproduces CEP 2015 eq. 14 (so closed-loop tests exercise the published plant)."""

import numpy as np
from scipy import signal

from controller.control.published import actuator_model

from .sea_sim import SeaSimulation


def test_step_response_matches_eq_14() -> None:
    dt = 0.001
    model = actuator_model(2)
    sim = SeaSimulation(model, dt, delay_samples=0)
    rpm = 100.0
    torque = []
    for _ in range(300):
        sim.step(rpm)
        torque.append(sim.torque_nm)
    num, den = model.fixed_load_plant()
    t = np.arange(1, 301) * dt
    _, y = signal.step((num, den), T=np.concatenate([[0.0], t]))
    expected = y[1:] * rpm * 2 * np.pi / 60
    assert np.allclose(torque, expected, rtol=1e-3, atol=1e-3 * abs(expected[-1]))
