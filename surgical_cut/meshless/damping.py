"""What the integrators do to one vibration mode, and the scene ``damping`` that gives a
tissue's damping ratio (``docs/dynamics.md``).

Both integrators apply ``damping`` c [1/s] as a mass-proportional force -c M v, taken at the
step's end (the explicit step divides the velocity by 1 + c dt; the implicit step has
M (1 + c dt) on its diagonal). A mode of angular frequency omega [rad/s] then moves by a
complex factor z a step, x_n = Re(A z^n):

    symplectic Euler:  z^2 - (1 + 1 / (1 + c dt) - omega^2 dt^2 / (1 + c dt)) z
                       + 1 / (1 + c dt) = 0,            |z|^2 = 1 / (1 + c dt)
    backward Euler:    1 / z = 1 + c dt / 2 + i dt sqrt(omega^2 - c^2 / 4),
                       |z|^2 = 1 / (1 + c dt + omega^2 dt^2)

so the motion decays at sigma = -ln|z| / dt [1/s] and oscillates at arg(z) / dt [rad/s].
Without damping symplectic Euler keeps the amplitude; backward Euler loses a factor
1 / sqrt(1 + omega^2 dt^2) a step and its period lengthens by omega dt / atan(omega dt).
A tissue of damping ratio zeta at omega decays at zeta omega; the ``damping`` that gives the
simulated mode that decay (``damping_for_ratio``) solves |z|^2 = exp(-2 zeta omega dt):

    explicit:  c = (exp(2 zeta omega dt) - 1) / dt                 (about 2 zeta omega)
    implicit:  c = (exp(2 zeta omega dt) - 1 - omega^2 dt^2) / dt   (about 2 zeta omega
                                                                     - omega^2 dt)

Below ``implicit_ratio_floor`` (c = 0) backward Euler alone already damps more than the
tissue: only a shorter step gives a lower ratio.
"""

from __future__ import annotations

import cmath
import math

__all__ = ["step_factor", "decay_and_frequency", "damping_ratio", "damping_for_ratio",
           "implicit_ratio_floor"]

INTEGRATORS = ("explicit", "implicit")


def _check(integrator: str) -> None:
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")


def step_factor(omega: float, dt: float, damping: float, integrator: str) -> complex:
    """The factor z a step (one of the complex-conjugate pair: the phase's sign does not
    matter to the callers; real for an overdamped step) of a mode of ``omega`` [rad/s]
    under steps of ``dt`` [s] and ``damping`` c [1/s]."""
    _check(integrator)
    if integrator == "implicit":
        return 1.0 / (1.0 + 0.5 * damping * dt
                      + 1j * dt * cmath.sqrt(omega * omega - 0.25 * damping * damping))
    keep = 1.0 / (1.0 + damping * dt)
    half_trace = 0.5 * (1.0 + keep - omega * omega * dt * dt * keep)
    return half_trace + cmath.sqrt(half_trace * half_trace - keep)


def decay_and_frequency(z: complex, dt: float) -> tuple[float, float]:
    """The decay rate sigma [1/s] and angular frequency [rad/s] of the steps' factor ``z``."""
    return -math.log(abs(z)) / dt, abs(cmath.phase(z)) / dt


def damping_ratio(sigma: float, omega: float) -> float:
    """The damping ratio of a motion that decays at ``sigma`` [1/s] and oscillates at
    ``omega`` [rad/s]: sigma / sqrt(sigma^2 + omega^2) (its log decrement per period is
    2 pi sigma / omega)."""
    return sigma / math.hypot(sigma, omega)


def damping_for_ratio(ratio: float, omega: float, dt: float, integrator: str) -> float:
    """The scene ``damping`` c [1/s] under which a mode of ``omega`` [rad/s], stepped by
    ``dt`` [s], decays as a tissue of damping ``ratio`` (zeta) at omega does, at
    zeta omega [1/s] (the module docstring). Raises ValueError where the implicit step alone
    damps more (``ratio`` below ``implicit_ratio_floor``)."""
    _check(integrator)
    target = math.expm1(2.0 * ratio * omega * dt)
    if integrator == "implicit":
        target -= (omega * dt) ** 2
        if target < 0:
            raise ValueError(
                f"backward Euler's steps of {dt:g} s alone damp a {omega:g} rad/s mode at "
                f"ratio {implicit_ratio_floor(omega, dt):.3f}, above {ratio:g}: shorten the "
                f"step")
    return target / dt


def implicit_ratio_floor(omega: float, dt: float) -> float:
    """The damping ratio (in decay, sigma / omega) of backward Euler's steps of ``dt`` [s]
    alone on a mode of ``omega`` [rad/s]: ln(1 + omega^2 dt^2) / (2 omega dt), about
    omega dt / 2; the least ``damping_for_ratio`` can give."""
    return math.log1p((omega * dt) ** 2) / (2.0 * omega * dt)
