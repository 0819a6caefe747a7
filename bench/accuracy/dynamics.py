"""Dynamic accuracy of the meshless solver: the cantilever's first bending frequency and
damping for both integrators against scikit-fem's modal analysis, the scene ``damping``
that gives a chosen damping ratio, and a press-and-release against FEM's dynamic response.

The beam is ``reference/cantilever.py``'s (60 x 10 x 10 mm, E = 1 MPa, nu = 0.45,
rho = 1050 kg/m^3, clamped at x = 0). References (``reference/modal_fem.py``): scikit-fem on
quadratic tetrahedra with the consistent mass matrix, modes by shift-invert Lanczos on two
meshes, and Euler-Bernoulli and Timoshenko. Frequencies are found from a free vibration:
the beam sags under gravity to rest (backward Euler, damping 175 /s), gravity is switched
off and the tip (the centre of the free end, read through eq. 5) is recorded, every
millisecond (explicit) or every step (implicit); a damped cosine fitted to it (implicit:
from the second step, ``fit_release``) gives the frequency and the decay rate. The implicit solver's numbers are compared with backward
Euler's factor a step for the body's own frequency (``meshless/damping.py``). The press:
from rest, a body force of 1 g along -z held for HOLD_S, then released; FEM's response by
Newmark (average acceleration) and by backward Euler at the implicit solver's steps.

    .venv/bin/python -m bench dynamics [--quick]
    # writes docs/results/dynamics.md and dynamics.png
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import warp as wp

from bench.machine import RESULTS, Progress, commit, describe, write_doc
from surgical_cut.cut_surface import NodeCoupling
from surgical_cut.meshless import (Control, ImplicitSolver, Model, Solver, Substepper,
                                   sample_phyxels)
from surgical_cut.meshless.damping import (damping_for_ratio, damping_ratio,
                                           decay_and_frequency, implicit_ratio_floor,
                                           step_factor)
from surgical_cut.meshless.implicit.solver import IMPLICIT_STEP
from surgical_cut.reference.cantilever import Cantilever
from surgical_cut.reference.modal_fem import (cowper_shear_coefficient,
                                              euler_bernoulli_frequency, fem_beam, fem_modes,
                                              fem_response, timoshenko_frequency)
from surgical_cut.scene import load_scene

ACROSS = (4, 5, 8, 10)
QUICK_ACROSS = (4, 5)
FEM_CELLS = (4, 6)  # cells across the height; the last is the reference
#: [s] the free vibration recorded (about 3.5 periods)
FREE_S = 0.25
#: [s] a frame of the explicit runs: the tip's sampling
FRAME_S = 1e-3
#: the implicit solver's steps [s]: its default (a frame at 60 Hz) and a tenth of it
IMPLICIT_STEPS = (IMPLICIT_STEP, IMPLICIT_STEP / 10)
#: relaxation to the sagged state: backward Euler at its default step, this damping [1/s]
SAG_DAMPING, SAG_S = 175.0, 1.0
#: the press: 1 g held this long [s] (about 1.4 periods, so that the beam is moving at the
#: release), then PRESS_FREE_S [s] released
HOLD_S, PRESS_FREE_S = 0.1, 0.2
#: [s] the FEM time history's Newmark step (omega dt = 0.022: period error 4e-5)
NEWMARK_DT = 2.5e-4
#: the damping ratios whose scene damping is checked: (integrator, step [s], ratio)
RATIO_CHECKS = (("explicit", None, 0.05), ("implicit", IMPLICIT_STEPS[0], 0.5),
                ("implicit", IMPLICIT_STEPS[1], 0.1))
#: the resolution of the damping checks
CHECK_ACROSS = 5
#: the resolutions of the press (the explicit run costs the most there)
PRESS_ACROSS = (5, 8)


@dataclass(frozen=True)
class Fit:
    """A damped cosine a e^(-sigma t) cos(omega t + phase) + offset [m] fitted to a record:
    ``omega`` [rad/s], ``sigma`` [1/s], ``amplitude`` a [m], ``residual`` the rms misfit over
    the first sample's magnitude."""

    omega: float
    sigma: float
    amplitude: float
    residual: float

    @property
    def hz(self) -> float:
        return self.omega / (2 * math.pi)

    @property
    def ratio(self) -> float:
        """The damping ratio sigma / sqrt(sigma^2 + omega^2)."""
        return damping_ratio(self.sigma, self.omega)

    @property
    def log_decrement(self) -> float:
        """ln of the ratio of successive peaks, 2 pi sigma / omega."""
        return 2 * math.pi * self.sigma / self.omega


def fit_damped_cosine(t: np.ndarray, x: np.ndarray) -> Fit:
    """The damped cosine nearest ``x`` [m] at times ``t`` [s] (uniform) in least squares,
    started from the two-term linear recurrence x_(n+1) = p x_n + q x_(n-1) that fits best
    (exact for one sampled damped mode)."""
    rec = np.column_stack([x[1:-1], x[:-2]])
    p, q = np.linalg.lstsq(rec, x[2:], rcond=None)[0]
    root = complex(np.roots([1.0, -p, -q])[0])
    dt = t[1] - t[0]
    sigma0, omega0 = -math.log(abs(root)) / dt, abs(np.angle(root)) / dt
    t0 = t - t[0]

    def model(tt, a, b, sigma, omega, offset):
        return np.exp(-sigma * tt) * (a * np.cos(omega * tt) + b * np.sin(omega * tt)) + offset

    (a, b, sigma, omega, offset), _ = scipy.optimize.curve_fit(
        model, t0, x, p0=[x[0], 0.0, sigma0, omega0, 0.0], maxfev=20000)
    misfit = np.sqrt(np.mean((model(t0, a, b, sigma, omega, offset) - x) ** 2)) / abs(x[0])
    return Fit(abs(omega), sigma, math.hypot(a, b), float(misfit))


class MeshlessBeam:
    """The cantilever's meshless body at ``across`` phyxels across its height, run in phases
    of constant gravity, each a solver of its own over the same model (a captured frame
    keeps the gravity it was captured with), the tip's z displacement recorded."""

    def __init__(self, beam: Cantilever, across: int, device: str):
        self.beam, self.across = beam, across
        spacing = beam.height / across
        self.scene = load_scene(beam.scene(spacing, damping=0.0))
        self.model = Model(sample_phyxels(self.scene, device=device), self.scene.material,
                           spacing, device)
        self.probe = NodeCoupling(self.model, beam.tip[None])
        self.device = device
        self.substeps = 0

    def stepper(self, integrator: str, load: float, damping: float,
                step: float | None) -> Substepper:
        """A fresh stepper at rest: gravity ``load`` [m/s^2] along -z, ``damping`` [1/s],
        the implicit solver's longest ``step`` [s]."""
        gravity = (0.0, 0.0, -load)
        if integrator == "implicit":
            solver = ImplicitSolver(self.model, gravity, damping, max_step=step)
        else:
            solver = Solver(self.model, gravity, damping)
        return Substepper(solver)

    def tip(self, stepper: Substepper) -> float:
        u, _ = self.probe.displacements(stepper.solver, stepper.state)
        return float(u.numpy()[0, 2])

    def sagged(self) -> Substepper:
        """The beam relaxed to rest under gravity (``SAG_DAMPING``, ``SAG_S``)."""
        stepper = self.stepper("implicit", self.beam.gravity, SAG_DAMPING, IMPLICIT_STEP)
        control = Control(self.device)
        for _ in range(round(SAG_S / IMPLICIT_STEP)):
            stepper.frame(control, IMPLICIT_STEP)
        return stepper

    def record(self, phases: list[tuple[float, float]], integrator: str, damping: float,
               step: float | None = None, start: Substepper | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and the tip's z displacement [m] through ``phases`` of (gravity
        [m/s^2] along -z, duration [s]), from ``start``'s state (None: rest); a sample a
        frame (FRAME_S explicit, ``step`` implicit), the first at t = 0."""
        frame = step if integrator == "implicit" else FRAME_S
        previous = start
        times, tips = [0.0], [None]
        control = Control(self.device)
        for load, duration in phases:
            stepper = self.stepper(integrator, load, damping, step)
            if previous is not None:
                stepper.state.assign(previous.state)
            if tips[0] is None:
                tips[0] = self.tip(stepper)
            for _ in range(round(duration / frame)):
                self.substeps += stepper.frame(control, frame).substeps
                times.append(times[-1] + frame)
                tips.append(self.tip(stepper))
            previous = stepper
        return np.array(times), np.array(tips)


def fit_release(t: np.ndarray, tip: np.ndarray, integrator: str) -> Fit:
    """The first mode's fit to a free vibration's record. An implicit record is fitted from
    its second sample: the first step carries the release's higher modes (the second
    bending pair keeps 0.12 of its amplitude over a step of 1/60 s), which a one-mode fit
    would take for extra damping."""
    skip = 1 if integrator == "implicit" else 0
    return fit_damped_cosine(t[skip:], tip[skip:])


def free_vibration(body: MeshlessBeam, sagged: Substepper, integrator: str, damping: float,
                   step: float | None) -> tuple[np.ndarray, np.ndarray, Fit, float]:
    """The free vibration after the sag's release: times, tip, its fit and the run [s]."""
    t0 = time.perf_counter()
    t, tip = body.record([(0.0, FREE_S)], integrator, damping, step, start=sagged)
    wp.synchronize_device(body.device)
    return t, tip, fit_release(t, tip, integrator), time.perf_counter() - t0


def press(t: float) -> float:
    """The press's body force [m/s^2] along -z at time ``t`` [s]: 1 g, then released."""
    return Cantilever().gravity if t < HOLD_S else 0.0


def press_summary(t: np.ndarray, tip: np.ndarray) -> dict:
    """The press's peak [m] (the deepest tip while held) and, after the release, the
    largest swing [m] and a damped cosine's fit (``Fit``)."""
    held, free = t <= HOLD_S + 1e-9, t >= HOLD_S - 1e-9
    return {"peak": float(-tip[held].min()), "swing": float(np.abs(tip[free]).max()),
            "fit": fit_damped_cosine(t[free], tip[free])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"only {QUICK_ACROSS} phyxels across")
    parser.add_argument("--across", type=int, nargs="+",
                        help=f"these phyxels across (default {ACROSS})")
    args = parser.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = "cpu"
    beam = Cantilever()
    across_list = args.across or (QUICK_ACROSS if args.quick else ACROSS)
    progress = Progress(len(FEM_CELLS) + 2 + len(across_list))

    import skfem

    fem = {}
    for cells in FEM_CELLS:
        progress.step(f"scikit-fem modes, {cells} cells across")
        t0 = time.perf_counter()
        system = fem_beam(beam, cells)
        hz, shapes = fem_modes(system, 8)
        # the vertical one of the first pair of bending modes: the tip moves most along z
        vertical = max((0, 1), key=lambda k: abs(shapes[system.tip, k]))
        fem[cells] = {"system": system, "hz": hz, "vertical": hz[vertical],
                      "s": time.perf_counter() - t0}
        progress.say(f"scikit-fem {cells} across ({system.dofs} dofs): "
                     + ", ".join(f"{f:.3f}" for f in hz) + " Hz")
    reference = fem[FEM_CELLS[-1]]["vertical"]
    omega_fem = 2 * math.pi * reference
    history_system = fem[FEM_CELLS[0]]["system"]
    progress.step("scikit-fem press, Newmark")
    duration = HOLD_S + PRESS_FREE_S
    fem_press = {"newmark": fem_response(history_system, press, NEWMARK_DT, duration)}
    progress.step("scikit-fem press, backward Euler")
    for step in IMPLICIT_STEPS:
        fem_press[step] = fem_response(history_system, press, step, duration,
                                       scheme="backward_euler")

    rows, curves, press_runs, checks = [], {}, {}, []
    for across in across_list:
        progress.step(f"meshless, {across} phyxels across")
        body = MeshlessBeam(beam, across, device)
        sagged = body.sagged()
        sag = body.tip(sagged)
        explicit_dt = None
        runs = [("explicit", None)] + [("implicit", s) for s in IMPLICIT_STEPS]
        for integrator, step in runs:
            body.substeps = 0
            t, tip, fit, secs = free_vibration(body, sagged, integrator, 0.0, step)
            row = {"across": across, "phyxels": body.model.count, "integrator": integrator,
                   "step": step, "sag": sag, "fit": fit, "run_s": secs,
                   "substeps": body.substeps}
            if integrator == "explicit":
                explicit_omega = fit.omega
                explicit_dt = FREE_S / body.substeps
                row["dt"] = explicit_dt
            else:
                row["dt"] = step
                row["theory"] = step_factor(explicit_omega, step, 0.0, "implicit")
                z = math.exp(-fit.sigma * step) * complex(math.cos(fit.omega * step),
                                                          math.sin(fit.omega * step))
                row["underlying_hz"] = abs((1 / z).imag) / step / (2 * math.pi)
                # backward Euler's 1/z has real part 1 + c dt / 2: what the fit's exceeds
                # it by, as a damping [1/s] the step adds to backward Euler's own
                row["extra_damping"] = 2 * ((1 / z).real - 1) / step
            rows.append(row)
            curves[(across, integrator, step)] = (t, tip)
            progress.say(f"{across} across {integrator} {step}: {fit.hz:.3f} Hz, "
                         f"ratio {fit.ratio:.4f}, misfit {fit.residual:.1e}, {secs:.1f} s")
        if across == CHECK_ACROSS:
            for integrator, step, ratio in RATIO_CHECKS:
                dt = explicit_dt if integrator == "explicit" else step
                damping = damping_for_ratio(ratio, explicit_omega, dt, integrator)
                _, _, fit, _ = free_vibration(body, sagged, integrator, damping, step)
                checks.append({"integrator": integrator, "step": step, "dt": dt,
                               "ratio": ratio, "omega": explicit_omega, "damping": damping,
                               "fit": fit, "naive": 2 * ratio * explicit_omega})
                progress.say(f"ratio {ratio} {integrator} {step}: damping {damping:.2f} /s,"
                             f" decay/omega {fit.sigma / explicit_omega:.4f}")
        if across in PRESS_ACROSS or across == across_list[-1] and not press_runs:
            press_runs[across] = {}
            for integrator, step in runs:
                t0 = time.perf_counter()
                t, tip = body.record([(beam.gravity, HOLD_S), (0.0, PRESS_FREE_S)],
                                     integrator, 0.0, step)
                press_runs[across][(integrator, step)] = (t, tip, time.perf_counter() - t0)
    progress.close()
    write_chart(curves, fem_press, press_runs, across_list, reference, omega_fem)
    write_results(beam, fem, rows, checks, fem_press, press_runs, skfem.__version__,
                  across_list)


def step_name(integrator: str, step: float | None) -> str:
    if integrator == "explicit":
        return "explicit (symplectic Euler)"
    return f"implicit, steps of 1/{round(1 / step)} s"


def write_chart(curves, fem_press, press_runs, across_list, reference_hz, omega_fem) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finest = across_list[-1]
    pressed = max(press_runs)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 8))
    styles = {"explicit": dict(color="C0", lw=1.2), IMPLICIT_STEPS[0]: dict(
        color="C3", marker="o", ms=4, lw=1), IMPLICIT_STEPS[1]: dict(color="C2", lw=1.2)}
    for (across, integrator, step), (t, tip) in curves.items():
        if across != finest:
            continue
        style = styles["explicit" if integrator == "explicit" else step]
        top.plot(t * 1e3, tip * 1e3, label=f"meshless {step_name(integrator, step)}", **style)
    t, _ = curves[(finest, "explicit", None)]
    sag = curves[(finest, "explicit", None)][1][0]
    top.plot(t * 1e3, sag * np.cos(omega_fem * t) * 1e3, "k--", lw=0.8,
             label=f"undamped at scikit-fem's first mode, {reference_hz:.2f} Hz")
    top.set(title=f"Free vibration after the gravity sag's release, {finest} phyxels across",
            xlabel="time ms", ylabel="tip z mm")
    top.legend(fontsize=8, loc="lower right")
    t, tip = fem_press["newmark"]
    bottom.plot(t * 1e3, tip * 1e3, "k-", lw=1.5, label="scikit-fem P2, Newmark")
    t, tip = fem_press[IMPLICIT_STEPS[0]]
    bottom.plot(t * 1e3, tip * 1e3, "k:", marker="s", ms=3, lw=1,
                label=f"scikit-fem P2, backward Euler 1/{round(1 / IMPLICIT_STEPS[0])} s")
    for (integrator, step), (t, tip, _) in press_runs[pressed].items():
        style = styles["explicit" if integrator == "explicit" else step]
        bottom.plot(t * 1e3, tip * 1e3, label=f"meshless {step_name(integrator, step)}",
                    **style)
    bottom.axvline(HOLD_S * 1e3, color="grey", lw=0.6)
    bottom.set(title=f"Press (1 g body force, held {HOLD_S * 1e3:.0f} ms) and release, "
               f"{pressed} phyxels across", xlabel="time ms", ylabel="tip z mm")
    bottom.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(RESULTS / "dynamics.png", dpi=90)
    plt.close(fig)


def write_results(beam, fem, rows, checks, fem_press, press_runs, skfem_version,
                  across_list) -> None:
    reference = fem[FEM_CELLS[-1]]["vertical"]
    eb, timo = euler_bernoulli_frequency(beam), timoshenko_frequency(beam)
    lines = [
        "# Meshless dynamics: the cantilever's first bending frequency, damping, a press",
        "",
        f"Machine: {describe()} (shared with other jobs: times are under load); code "
        f"{commit()}. Written by `python -m bench dynamics`.",
        "",
        f"Beam {beam.length * 1e3:.0f} x {beam.width * 1e3:.0f} x {beam.height * 1e3:.0f} mm, "
        f"E = {beam.youngs_modulus / 1e6:g} MPa, nu = {beam.poisson_ratio}, "
        f"rho = {beam.density:g} kg/m^3, clamped at x = 0. Its section is square: the "
        "bending modes come in pairs (y and z).",
        "",
        f"## References (scikit-fem {skfem_version}, nobody here wrote them)",
        "",
        "| reference | dofs | modes Hz (1st, 2nd bending pairs; torsion; axial) | time s |",
        "|---|---:|---|---:|"]
    for cells, r in fem.items():
        lines.append(f"| scikit-fem P2 tetrahedra, consistent mass, {cells} cells across "
                     f"({'x'.join(map(str, r['system'].cells))}) | {r['system'].dofs:,} | "
                     + ", ".join(f"{f:.3f}" for f in r["hz"]) + f" | {r['s']:.1f} |")
    coarse, fine = (fem[c]["vertical"] for c in FEM_CELLS)
    lines += [
        f"| Euler-Bernoulli (beta L = 1.8751) | | {eb:.3f} | |",
        f"| Timoshenko (Cowper's shear coefficient "
        f"{cowper_shear_coefficient(beam.poisson_ratio):.3f}) | | {timo:.3f} | |",
        "",
        f"Mesh convergence: the first frequency moves by {fine / coarse - 1:+.2%} from "
        f"{FEM_CELLS[0]} to {FEM_CELLS[1]} cells across; the reference is {reference:.3f} Hz "
        f"({FEM_CELLS[1]} across, the vertical mode of the first pair). It is "
        f"{reference / timo - 1:+.1%} above Timoshenko's beam: the clamped face holds the "
        "section's Poisson contraction, which a beam theory does not.",
        "",
        "## First bending frequency, free vibration",
        "",
        "Error against the reference. The implicit rows also give the frequency that the "
        "steps' factor z implies for the body, Im(1/z) / (2 pi dt) (backward Euler: "
        "1/z = 1 + i omega dt), and backward Euler's theory for the explicit row's "
        "frequency at that step: |z| = 1 / sqrt(1 + (omega dt)^2), "
        "arg z = atan(omega dt); the damping the step adds to backward Euler's own, "
        "2 (Re(1/z) - 1) / dt (0 for backward Euler undamped). Damping ratio "
        "sigma / sqrt(sigma^2 + omega^2) of the fitted decay sigma; log decrement "
        "2 pi sigma / omega.",
        "",
        "| across | phyxels | integrator | step ms | tip sag mm | frequency Hz | error | "
        "damping ratio | log decrement | amplitude a step (theory) | frequency, theory Hz "
        "| body's frequency Hz (error) | extra damping /s | fit misfit | run s |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        f = r["fit"]
        if r["integrator"] == "implicit":
            z = r["theory"]
            _, theory_w = decay_and_frequency(z, r["dt"])
            amp = f"{math.exp(-f.sigma * r['dt']):.4f} ({abs(z):.4f})"
            theory = f"{theory_w / (2 * math.pi):.3f}"
            body = f"{r['underlying_hz']:.3f} ({r['underlying_hz'] / reference - 1:+.1%})"
            extra = f"{r['extra_damping']:.2f}"
        else:
            amp, theory, body, extra = f"{math.exp(-f.sigma * r['dt']):.6f} (1)", "", "", ""
        lines.append(f"| {r['across']} | {r['phyxels']:,} | {r['integrator']} | "
                     f"{r['dt'] * 1e3:.4g} | {-r['sag'] * 1e3:.4f} | {f.hz:.3f} | "
                     f"{f.hz / reference - 1:+.1%} | {f.ratio:.4f} | {f.log_decrement:.4f} | "
                     f"{amp} | {theory} | {body} | {extra} | {f.residual:.1e} | {r['run_s']:.1f} |")
    lines += [
        "",
        "## Damping: what `material.damping` gives",
        "",
        "Both integrators apply `damping` c [1/s] as a mass-proportional force -c M v at "
        "the step's end (`meshless/damping.py`): a mode of omega decays at c/2 in the "
        "continuum (damping ratio c / (2 omega)), and backward Euler adds its own. To make "
        "the first mode decay as a tissue of damping ratio zeta at omega does (at "
        "zeta omega), set",
        "",
        "    explicit:  c = (exp(2 zeta omega dt) - 1) / dt                (about 2 zeta omega)",
        "    implicit:  c = (exp(2 zeta omega dt) - 1 - (omega dt)^2) / dt  (about 2 zeta omega "
        "- omega^2 dt)",
        "",
        "(`damping_for_ratio`). The implicit solver cannot go below "
        "ln(1 + (omega dt)^2) / (2 omega dt) (about omega dt / 2) at its step: "
        + ", ".join(f"{implicit_ratio_floor(2 * math.pi * reference, s):.3f} at 1/"
                    f"{round(1 / s)} s" for s in IMPLICIT_STEPS)
        + f" for this beam's {reference:.2f} Hz. Checked at {CHECK_ACROSS} phyxels across, "
        "omega the explicit run's frequency there:",
        "",
        "| integrator | step ms | target ratio | damping c /s (2 zeta omega) | measured "
        "decay / omega | measured damping ratio | frequency Hz |",
        "|---|---:|---:|---:|---:|---:|---:|"]
    for c in checks:
        f = c["fit"]
        lines.append(f"| {c['integrator']} | {c['dt'] * 1e3:.4g} | {c['ratio']} | "
                     f"{c['damping']:.2f} ({c['naive']:.2f}) | {f.sigma / c['omega']:.4f} | "
                     f"{f.ratio:.4f} | {f.hz:.3f} |")
    lines += [
        "",
        "## Press and release",
        "",
        f"From rest, a body force of 1 g along -z held {HOLD_S * 1e3:.0f} ms, then "
        f"released ({PRESS_FREE_S * 1e3:.0f} ms more). scikit-fem on the "
        f"{FEM_CELLS[0]}-across P2 mesh (first frequency within "
        f"{abs(coarse / reference - 1):.1%} of the reference), no damping. Peak: the "
        "deepest tip while held (a suddenly applied load overshoots to twice the static "
        "sag); swing: the largest |tip| after the release; frequency and damping ratio of "
        "a damped cosine fitted after the release.",
        "",
        "| model | step ms | peak mm | swing after release mm | frequency Hz | damping ratio "
        "| run s |",
        "|---|---:|---:|---:|---:|---:|---:|"]
    t, tip = fem_press["newmark"]
    s = press_summary(t, tip)
    lines.append(f"| scikit-fem, Newmark | {NEWMARK_DT * 1e3:g} | {s['peak'] * 1e3:.4f} | "
                 f"{s['swing'] * 1e3:.4f} | {s['fit'].hz:.3f} | {s['fit'].ratio:.4f} | |")
    for step in IMPLICIT_STEPS:
        t, tip = fem_press[step]
        s = press_summary(t, tip)
        lines.append(f"| scikit-fem, backward Euler | {step * 1e3:.4g} | {s['peak'] * 1e3:.4f}"
                     f" | {s['swing'] * 1e3:.4f} | {s['fit'].hz:.3f} | {s['fit'].ratio:.4f} "
                     "| |")
    for across, runs in press_runs.items():
        for (integrator, step), (t, tip, secs) in runs.items():
            s = press_summary(t, tip)
            dt = FRAME_S if step is None else step
            lines.append(f"| meshless {across} across, {step_name(integrator, step)} | "
                         f"{dt * 1e3:.4g}{' (frame)' if step is None else ''} | "
                         f"{s['peak'] * 1e3:.4f} | {s['swing'] * 1e3:.4f} | {s['fit'].hz:.3f} "
                         f"| {s['fit'].ratio:.4f} | {secs:.1f} |")
    lines += ["", "![free vibration and press](dynamics.png)"]
    write_doc("dynamics.md", lines)


if __name__ == "__main__":
    main()
