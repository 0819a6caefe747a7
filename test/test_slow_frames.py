"""Slow frames lose nothing and change no cut: a node whose frames take five frame periods
takes every pose of a 1 kHz stream over DDS, and the same stream cuts the same surface
whether its frames come fast or slow."""

import time

import numpy as np
import trimesh

from surgical_cut import Simulation, load_scene
from surgical_cut.trajectories import make_trajectory

SLOWDOWN = 5  # frame periods a slowed frame takes


def test_frames_of_five_periods_take_every_pose_of_a_1khz_stream(
        make_node, still_scene, ros_env, processes, spin_until):
    node = make_node(device="cpu", scene=str(still_scene), diagnostics_period=60.0)
    step, slowed = node.sim.step, []

    def slow_step(dt):  # the test hook: each frame takes five periods of wall time
        time.sleep(SLOWDOWN / node.frame_rate)
        slowed.append(1)
        return step(dt)

    node.sim.step = slow_step
    tool = processes("surgical_cut.ros.fake_tool", {
        "scene": still_scene, "trajectory": "incision", "speed": 0.05, "rate": 1000.0,
        "lead_in": 0.5, "subscribers": 1}, env=ros_env)  # the node, answering itself
    traj = make_trajectory("incision", load_scene(still_scene).bounds, speed=0.05)
    published = 500 + int(traj.duration * 1000) + 1
    assert spin_until(node, lambda: tool.poll() is not None, 120.0), "the fake tool hangs"
    assert tool.returncode == 0, tool.stderr.read()
    assert spin_until(node, lambda: node.poses.accepted + node.lost.lost >= published, 30.0)
    values = dict(node.diagnostic_status().values)
    assert values["poses_accepted"] == str(published) and values["poses_lost"] == "0"
    assert "poses_rejected_queue_full" not in values and len(slowed) > 10


def _cut_circle(scene_path, poses_per_frame: int):
    """The fake tool's circle at 1 kHz through a simulation that takes ``poses_per_frame``
    poses a frame (a node whose frames take that many milliseconds), then 30 frames more."""
    scene = load_scene(scene_path)
    sim = Simulation(scene, device="cpu")
    blade = np.linalg.norm(np.subtract(scene.tool.blade_end, scene.tool.blade_start))
    traj = make_trajectory("circle", scene.bounds, speed=0.1, blade_length=blade)
    t = np.arange(0.0, traj.duration + 0.5, 0.001)
    positions, quats = traj.pose(t)
    for k in range(0, len(t), poses_per_frame):
        for j in range(k, min(k + poses_per_frame, len(t))):
            sim.push_tool_pose(t[j], positions[j], quats[j])
        sim.step(1 / 60)
    for _ in range(30):
        sim.step(1 / 60)
    return sim


def test_the_same_stream_cuts_the_same_surface_in_fast_and_slow_frames(still_scene):
    """Frames of one period (17 poses) against frames of five (83): the same cut, triangle
    for triangle and wall for wall, a cylinder and the block. (Where the vertices are is the
    body's motion, which is simulated for fewer frames in the slow run.)"""
    fast, slow = _cut_circle(still_scene, 17), _cut_circle(still_scene, 83)
    (v_fast, t_fast), (_, t_slow) = fast.surface(), slow.surface()
    np.testing.assert_array_equal(t_fast, t_slow)
    np.testing.assert_array_equal(fast.cut_walls(), slow.cut_walls())
    pieces = trimesh.Trimesh(v_fast, t_fast, process=False).split(only_watertight=False)
    assert len(pieces) == 2 and all(p.is_watertight for p in pieces)
