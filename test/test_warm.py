"""Warm before the first frame: a made Simulation has every kernel a session launches loaded,
and ``surgical_cut_warm`` fills the kernel cache."""

import dataclasses
import sys

import numpy as np
import pytest
import warp as wp

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.trajectories import make_trajectory
from surgical_cut.warm import main


def _loaded_variants() -> dict[str, int]:
    """How many compiled variants (device, block size) each of the package's Warp modules
    has loaded."""
    return {name: len(wp.get_module(name).execs) for name in list(sys.modules)
            if name.startswith("surgical_cut.")}


@pytest.mark.parametrize("integrator", ["implicit", "explicit"])
def test_a_session_loads_no_kernel_that_the_simulation_did_not_load_when_made(integrator):
    scene = load_scene(default_scene_path())
    scene = dataclasses.replace(scene, integrator=integrator, resolution=dataclasses.replace(
        scene.resolution, phyxel_spacing=0.01))
    sim = Simulation(scene, device="cpu")
    assert sim.kernels_s >= 0.0
    loaded = _loaded_variants()
    # the circle: a sweep, disks, refits, pieces cut loose and falling, the surface following
    blade = np.linalg.norm(np.subtract(scene.tool.blade_end, scene.tool.blade_start))
    traj = make_trajectory("circle", scene.bounds, speed=0.2, blade_length=blade)
    for t in np.arange(0.0, traj.duration + 0.3, 1 / 60):
        for s in np.arange(t, t + 1 / 60, 1 / 1000):
            p, q = traj.pose(s)
            sim.push_tool_pose(s, p[0], q[0])
        sim.step(1 / 60)
    assert sim.body.pieces.stats.pieces >= 2  # the cylinder came loose
    assert _loaded_variants() == loaded


def test_warm_command_reports_the_device_and_refuses_an_unknown_one(capsys):
    assert main(["--device", "cpu"]) == 0
    assert "every kernel ready on cpu" in capsys.readouterr().out
    assert main(["--device", "cuda:7"]) == 2
    assert "'cuda:7' is not available" in capsys.readouterr().err
