"""Shared fixtures: DDS isolation for tests that start ROS processes.

Every test that spins DDS gets its own ROS_DOMAIN_ID (unique within this pytest process and
spread by its pid across concurrent runs) and LOCALHOST discovery, for its own rclpy context
and for the processes it starts.
"""

import itertools
import os
import signal
import subprocess
import sys
import time

import pytest

_next = itertools.count()


@pytest.fixture
def domain_id():
    return 1 + (os.getpid() * 7 + next(_next)) % 100


@pytest.fixture
def ros_env(domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    return env


@pytest.fixture
def rclpy_context(domain_id, monkeypatch):
    """An initialised rclpy context on the test's domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    context.try_shutdown()


@pytest.fixture
def processes():
    """Starts ROS console modules as processes; stops what is still running at teardown."""
    started = []

    def start(module, params=(), env=None, ros_args=(), **kwargs):
        cmd = [sys.executable, "-m", module, "--ros-args", *ros_args]
        for name, value in dict(params).items():
            cmd += ["-p", f"{name}:={value}"]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, **kwargs)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _spin_until(node, done, timeout_s):
    """Spins ``node`` until ``done()`` or the timeout; returns ``done()``."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    end = time.monotonic() + timeout_s
    try:
        while not done() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
    return done()


@pytest.fixture
def spin_until():
    return _spin_until


class FakeClock:
    """A monotonic clock [s] that moves only when the test says (``advance``): the node's
    ``stopwatch`` hook, for what depends on time."""

    def __init__(self, start: float = 1000.0):
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def fake_clock():
    return FakeClock()


@pytest.fixture
def coarse_scene(tmp_path):
    """The default scene with 10 mm phyxels (a few dozen): for tests of the node's
    plumbing, which count and compare, and must keep frames short on a busy 2-core machine."""
    import yaml

    from surgical_cut import default_scene_path

    scene = yaml.safe_load(default_scene_path().read_text())
    scene["resolution"]["phyxel_spacing"] = 0.01
    path = tmp_path / "coarse_scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


@pytest.fixture
def still_scene(tmp_path):
    """The default scene with coarse phyxels, heavy damping and no gravity: a body at rest
    that only the blade changes, and that comes to rest soon after the tool leaves."""
    import yaml

    from surgical_cut import default_scene_path

    scene = yaml.safe_load(default_scene_path().read_text())
    scene["resolution"]["phyxel_spacing"] = 0.01
    scene["material"]["damping"] = 60.0
    scene["gravity"] = [0.0, 0.0, 0.0]
    path = tmp_path / "still_scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


@pytest.fixture
def make_node(rclpy_context):
    """Builds SurgicalCutNode in this process with parameter overrides (and its
    ``stopwatch`` test hook); destroys them all."""
    from rclpy.parameter import Parameter

    from surgical_cut.ros.node import SurgicalCutNode

    made = []

    def make(stopwatch=time.perf_counter, **params):
        # the node answers poses itself unless a test asks for its haptic process: take_pose
        # then publishes the wrench, and no child process starts per node
        params.setdefault("haptic_process", False)
        params.setdefault("frame_niceness", 0)  # the test process's own thread: left as it is
        made.append(SurgicalCutNode(stopwatch=stopwatch, context=rclpy_context,
                                    parameter_overrides=[Parameter(name, value=value)
                                                         for name, value in params.items()]))
        return made[-1]

    yield make
    for n in made:
        n.close()
        n.destroy_node()
