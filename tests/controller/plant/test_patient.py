import math

import pytest

from controller.control.gait_reference import GaitReference
from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.patient import (
    CompliantParameters,
    FatiguingParameters,
    FatiguingPatient,
    ResistingParameters,
    SpasticParameters,
    WalkerParameters,
    make_patient,
)


def test_every_behaviour_has_a_model() -> None:
    for b in PatientBehaviour:
        p = make_patient(b)
        assert p.behaviour is b
        assert math.isfinite(p.torque_nm(1.0, 0.3, 0.2))


def test_held_constrains_and_others_do_not() -> None:
    assert make_patient(PatientBehaviour.HELD).constrains_leg
    for b in PatientBehaviour:
        if b is not PatientBehaviour.HELD:
            assert not make_patient(b).constrains_leg


def test_compliant_puts_no_torque_by_default() -> None:
    p = make_patient(PatientBehaviour.COMPLIANT)
    assert p.torque_nm(3.0, 1.2, -2.0) == 0.0
    toned = make_patient(PatientBehaviour.COMPLIANT, CompliantParameters(tone_stiffness_nm_per_rad=5.0))
    assert toned.torque_nm(0.0, 0.2, 0.0) == pytest.approx(-1.0)


def test_resisting_pushes_back_towards_its_own_angle_and_is_capped() -> None:
    p = make_patient(PatientBehaviour.RESISTING, ResistingParameters(intended_angle_rad=0.2))
    assert p.torque_nm(0.0, 0.3, 0.0) == pytest.approx(-30.0)
    assert p.torque_nm(0.0, 0.1, 0.0) == pytest.approx(30.0)
    assert p.torque_nm(0.0, 1.5, 0.0) == pytest.approx(-40.0)  # max_torque_nm
    assert p.torque_nm(0.0, 0.2, 1.0) == pytest.approx(-8.0)  # damping


def test_walker_targets_the_gait_profile() -> None:
    gait = GaitReference(cycle_time_s=2.0)
    p = make_patient(PatientBehaviour.WALKER, WalkerParameters(gait=gait))
    for t in (0.0, 0.5, 1.3):
        progress, angle, velocity = gait.at_time(t)
        assert p.gait_progress(t) == pytest.approx(progress)
        # On the profile the walker puts no corrective torque.
        assert p.torque_nm(t, angle, velocity) == pytest.approx(0.0, abs=1e-9)
        assert p.torque_nm(t, angle + 0.1, velocity) < 0.0


def test_spastic_catch_only_above_threshold_and_rises_sharply() -> None:
    params = SpasticParameters(threshold_rad_per_s=1.0, gain_nm_s_per_rad=15.0, max_torque_nm=25.0)
    p = make_patient(PatientBehaviour.SPASTIC, params)
    assert p.torque_nm(0.0, 0.5, 0.9) == 0.0
    assert p.torque_nm(0.0, 0.5, -0.9) == 0.0
    t12 = p.torque_nm(0.0, 0.5, 1.2)
    t16 = p.torque_nm(0.0, 0.5, 1.6)
    assert t12 < 0.0 and t16 < t12
    assert abs(t16) / abs(t12) > (0.6 / 0.2)  # faster than linear in the excess speed
    assert p.torque_nm(0.0, 0.5, 10.0) == pytest.approx(-25.0)
    assert p.torque_nm(0.0, 0.5, -10.0) == pytest.approx(25.0)


def test_fatiguing_effort_fades_with_time_constant() -> None:
    params = FatiguingParameters(time_constant_s=120.0, floor_fraction=0.25)
    p = FatiguingPatient(params)
    fresh = p.torque_nm(0.0, 0.1, 0.0)
    later = p.torque_nm(120.0, 0.1, 0.0)
    tired = p.torque_nm(3600.0, 0.1, 0.0)
    assert later / fresh == pytest.approx(0.25 + 0.75 * math.exp(-1.0))
    assert tired / fresh == pytest.approx(0.25, abs=1e-6)


def test_wrong_parameters_for_behaviour_refused() -> None:
    with pytest.raises(ConfigurationError, match="SpasticParameters"):
        make_patient(PatientBehaviour.SPASTIC, ResistingParameters())
    with pytest.raises(ConfigurationError, match="stiffness_nm_per_rad"):
        ResistingParameters(stiffness_nm_per_rad=-1.0)
    with pytest.raises(ConfigurationError, match="threshold_rad_per_s"):
        SpasticParameters(threshold_rad_per_s=float("nan"))


def test_patient_parameters_from_plain_numbers() -> None:
    from controller.errors import ConfigurationError
    from controller.modes import PatientBehaviour
    from controller.plant.patient import ResistingParameters, WalkerParameters, patient_parameters

    resisting = patient_parameters(PatientBehaviour.RESISTING, {"stiffness_nm_per_rad": 30.0})
    assert isinstance(resisting, ResistingParameters) and resisting.stiffness_nm_per_rad == 30.0
    walker = patient_parameters(PatientBehaviour.WALKER, {"cycle_time_s": 2.2})
    assert isinstance(walker, WalkerParameters) and walker.gait.cycle_time_s == 2.2
    for bad in ({"stiffnes": 1.0}, {"stiffness_nm_per_rad": float("nan")}, {"stiffness_nm_per_rad": "1"}):
        try:
            patient_parameters(PatientBehaviour.RESISTING, bad)  # type: ignore[arg-type]
        except ConfigurationError:
            continue
        raise AssertionError(f"{bad} was accepted")
