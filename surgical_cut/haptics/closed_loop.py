"""The closed loop of a hand, a haptic device and the simulation, run offline on simulated
time (``closed_loop``): for tests of the loop's stability and the comparison of renderers.

Every haptic tick the renderer answers the device's position, the device moves under that
force and the hand's spring, and its pose joins the simulation's queue. Every
``frame_ticks`` ticks a frame starts with the poses queued so far; its model reaches the
renderer ``frame_ticks`` ticks later, as a frame that takes its whole period would (a frame
that takes longer than its period is a larger ``frame_ticks``). A reference is the same
loop with a frame every tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .device import HapticDevice
from .local_model import LocalModel
from .renderer import HapticRenderer

if TYPE_CHECKING:  # the simulation imports this package's models
    from ..simulation import Simulation

__all__ = ["LoopTrace", "closed_loop"]


@dataclass(frozen=True)
class LoopTrace:
    """One run of the loop: per tick, ``times`` [s] (T,), the device's ``positions`` [m]
    (T, 3), the hand's ``targets`` [m] (T, 3) and the rendered ``forces`` [N] (T, 3);
    ``work_in`` [J], the work the rendered force did on the device over the run (positive:
    the simulation gave the device energy); ``frames`` run."""

    times: np.ndarray
    positions: np.ndarray
    targets: np.ndarray
    forces: np.ndarray
    work_in: float
    frames: int

    @property
    def largest_jump(self) -> float:
        """The largest change [N] of the force between consecutive ticks."""
        if len(self.forces) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.forces, axis=0), axis=1).max())

    @property
    def finite(self) -> bool:
        """Whether every force and position is finite."""
        return bool(np.isfinite(self.forces).all() and np.isfinite(self.positions).all())


def closed_loop(sim: Simulation, renderer: HapticRenderer, device: HapticDevice,
                frame_ticks: int = 17) -> LoopTrace:
    """Runs the device's script to its end against ``sim`` through ``renderer``.

    Args:
        sim: a simulation with the tool's poses to come from the device.
        renderer: turns each frame's ``LocalModel`` into a wrench per tick.
        device: the device and the hand's script; its rate is the haptic rate.
        frame_ticks: ticks between frame starts (a frame of ``frame_ticks`` device ticks of
            simulated time; 1: a frame every tick, the reference).
    """
    if frame_ticks < 1:
        raise ValueError(f"frame_ticks must be >= 1, got {frame_ticks!r}")
    q = np.asarray(device.script.quat_xyzw, np.float64)
    times, positions, targets, forces = [], [], [], []
    pending: LocalModel | None = None
    frames = tick = 0
    while not device.done:
        force, _ = renderer.wrench(device.position, device.time)
        targets.append(device.script.target(device.time))
        x = device.step(force)
        times.append(device.time)
        positions.append(x)
        forces.append(force)
        sim.push_tool_pose(device.time, x, q)
        tick += 1
        if tick % frame_ticks == 0:
            if pending is not None:  # the last frame is done: its model reaches the loop
                renderer.update(pending)
            sim.step(frame_ticks * device.dt)
            frames += 1
            pending = sim.local_model()
            if frame_ticks == 1:
                renderer.update(pending)
                pending = None
    return LoopTrace(np.array(times), np.array(positions), np.array(targets),
                     np.array(forces), device.work_in, frames)
