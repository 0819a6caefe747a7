"""The cantilever's dynamics (issue 26): its first bending frequency against scikit-fem's
modal analysis, backward Euler's numerical damping against its theory, and the scene damping
that gives a chosen damping ratio (``bench/accuracy/dynamics.py`` measures more
resolutions and the press; ``docs/results/dynamics.md``)."""

import math

import pytest

from bench.accuracy.dynamics import FRAME_S, MeshlessBeam, fit_release
from surgical_cut.meshless.damping import (damping_for_ratio, implicit_ratio_floor,
                                           step_factor)
from surgical_cut.meshless.implicit.solver import IMPLICIT_STEP
from surgical_cut.reference.cantilever import Cantilever
from surgical_cut.reference.modal_fem import (euler_bernoulli_frequency, fem_beam, fem_modes,
                                              timoshenko_frequency)

ACROSS = 4
#: [s] the free vibration the test records: two periods
FREE_S = 0.15


@pytest.fixture(scope="module")
def beam():
    body = MeshlessBeam(Cantilever(), ACROSS, "cpu")
    return body, body.sagged()


def free_fit(beam, integrator, damping=0.0, step=None):
    body, sagged = beam
    t, tip = body.record([(0.0, FREE_S)], integrator, damping, step, start=sagged)
    return fit_release(t, tip, integrator)


@pytest.fixture(scope="module")
def explicit_fit(beam):
    return free_fit(beam, "explicit")


@pytest.fixture(scope="module")
def explicit_omega(explicit_fit):
    return explicit_fit.omega


@pytest.fixture(scope="module")
def fem_hz():
    """scikit-fem's two lowest frequencies [Hz], 4 cells across (0.2 % above 6 across)."""
    return fem_modes(fem_beam(Cantilever(), 4), 2)[0]


def test_scikit_fem_first_modes_are_a_bending_pair_between_the_beam_theories(fem_hz):
    beam, hz = Cantilever(), fem_hz
    # the square section bends alike in y and z; shear lowers the frequency below
    # Euler-Bernoulli's, and the clamped face (which holds the section's Poisson
    # contraction) raises it above Timoshenko's
    assert hz[1] == pytest.approx(hz[0], rel=1e-3)
    assert timoshenko_frequency(beam) < hz[0] < euler_bernoulli_frequency(beam)


def test_the_explicit_first_bending_frequency_is_fem_s(explicit_omega, fem_hz):
    # 4 across the material is 2.5-2.9 % too soft statically (meshless_accuracy), so its
    # frequency about half that too low: -1.3 % measured; 2.5 % leaves the fit's and the
    # coarse FEM mesh's few tenths of a percent
    assert explicit_omega / (2 * math.pi) == pytest.approx(fem_hz[0], rel=0.025)


def test_symplectic_euler_keeps_the_amplitude_without_damping(explicit_fit):
    assert explicit_fit.ratio < 1e-3


def test_the_implicit_solver_damps_and_slows_as_backward_euler(beam, explicit_omega):
    fit = free_fit(beam, "implicit", step=IMPLICIT_STEP)
    z = step_factor(explicit_omega, IMPLICIT_STEP, 0.0, "implicit")
    # omega dt = 1.4 at a step a frame: 0.57 of the amplitude a step, 2/3 of the frequency
    assert math.exp(-fit.sigma * IMPLICIT_STEP) == pytest.approx(abs(z), rel=0.01)
    assert fit.omega * IMPLICIT_STEP == pytest.approx(math.atan(explicit_omega
                                                                * IMPLICIT_STEP), rel=0.01)


@pytest.mark.parametrize("integrator, ratio", [("implicit", 0.5), ("explicit", 0.05)])
def test_damping_for_ratio_gives_the_first_mode_that_decay(beam, explicit_omega, integrator,
                                                           ratio):
    body, _ = beam
    step = IMPLICIT_STEP if integrator == "implicit" else None
    if step is None:  # the explicit substep: a frame split into steps within the limit
        stable = body.stepper("explicit", 0.0, 0.0, None).solver.stable_dt
        dt = FRAME_S / math.ceil(FRAME_S / stable - 1e-9)
    else:
        dt = step
    damping = damping_for_ratio(ratio, explicit_omega, dt, integrator)
    fit = free_fit(beam, integrator, damping, step)
    assert fit.sigma / explicit_omega == pytest.approx(ratio, rel=0.03)


def test_the_step_factor_of_damping_for_ratio_decays_at_zeta_omega():
    omega, zeta = 85.0, 0.5  # above backward Euler's own 0.39 at 1/60 s
    for integrator, dt in (("explicit", 1e-5), ("implicit", 1 / 600), ("implicit", 1 / 60)):
        z = step_factor(omega, dt, damping_for_ratio(zeta, omega, dt, integrator), integrator)
        assert -math.log(abs(z)) / dt == pytest.approx(zeta * omega, rel=1e-9)


def test_damping_for_ratio_refuses_less_than_backward_euler_damps_alone():
    omega, dt = 85.0, 1 / 60
    floor = implicit_ratio_floor(omega, dt)
    assert damping_for_ratio(floor, omega, dt, "implicit") == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="shorten the step"):
        damping_for_ratio(0.9 * floor, omega, dt, "implicit")
