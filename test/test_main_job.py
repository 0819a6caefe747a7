"""The main job end to end: node and fake tool processes, PNG, timing summary, session bag
and its animation written; the session replays to the same surface."""

import json
import subprocess
import sys

import numpy as np
from PIL import Image, ImageSequence

from surgical_cut import default_scene_path
from surgical_cut.ros.animation import marker_surface
from surgical_cut.ros.bag import TYPESTORE, read_messages
from test_sessions import Checker, _replay


def _demo(args, env, timeout=240):
    return subprocess.run([sys.executable, "-m", "surgical_cut.ros.main_job", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _wall_pixels(image):
    """Pixels in the cut walls' dark red (red over three times green; tissue pink is under
    two), which shading keeps."""
    r, g = image[..., 0].astype(int), image[..., 1].astype(int)
    return int(((r > 3 * g) & (r > 20)).sum())


def test_main_job_writes_picture_timing_and_a_session_that_replays(
        rclpy_context, ros_env, processes, spin_until, tmp_path):
    out = tmp_path / "demo"
    run = _demo(["--out", str(out), "--duration", "1.0", "--trajectory", "incision"], ros_env)
    assert run.returncode == 0, run.stderr
    assert str(out / "surface.png") in run.stdout
    image = np.asarray(Image.open(out / "surface.png").convert("RGB"))
    assert image.shape[2] == 3 and (image != image[0, 0]).any(axis=2).mean() > 0.2
    summary = json.loads((out / "timing.json").read_text())
    assert summary["device"] == "cpu" and summary["frames"] > 0 and summary["poses_lost"] == 0
    assert summary["startup_s"] >= summary["kernels_s"] >= 0.0
    # 1 s of motion at 1 kHz: every moving pose arrives (DDS discovery may eat into the
    # 1 s lead-in at the start pose)
    assert summary["poses_accepted"] >= 1001, summary
    assert {"frame", "poses"} <= set(summary["stages"])
    assert "median ms" in (out / "timing.txt").read_text()
    assert "Traceback" not in run.stderr

    # the animation: the session's surfaces from the bag, uncut first, cut last
    gif = out / "session.gif"
    assert str(gif) in run.stdout
    with Image.open(gif) as animation:
        assert animation.format == "GIF" and animation.n_frames > 1
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(animation)]
    assert not np.array_equal(frames[0], frames[-1])
    assert _wall_pixels(frames[0]) == 0 < _wall_pixels(frames[-1])

    # the session bag: every pose the node took, and its surfaces; a replay reproduces them
    session = out / "session"
    topics = [topic for topic, _, _, _ in read_messages(session)]
    assert topics.count("/tool/measured_cp") == summary["poses_accepted"]
    # the animation's Marker decoder reads what rosbags' deserialiser reads
    marker = [d for _, _, _, d in read_messages(session, ["/tissue/surface"])][-1]
    points, face_rgb = marker_surface(marker)
    msg = TYPESTORE.deserialize_cdr(marker, "visualization_msgs/msg/Marker")
    assert len(points) == len(msg.points) > 0
    assert np.array_equal(points, [(p.x, p.y, p.z) for p in msg.points])
    colors = np.array([(c.r, c.g, c.b) for c in msg.colors], dtype=np.float64)
    assert np.array_equal(face_rgb, colors.reshape(-1, 3, 3).mean(axis=1))
    recorded = [d for _, _, _, d in read_messages(session, ["/tissue/mesh"])][-1]
    checker = Checker(rclpy_context, spin_until)
    try:
        replayed = _replay(processes, ros_env, checker, default_scene_path(), session,
                           tmp_path / "replay", fast=True)
    finally:
        checker.node.destroy_node()
    assert replayed == recorded


def test_main_job_reports_a_bad_scene_without_traceback(ros_env, tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text(default_scene_path().read_text().replace("density: 1050.0", "density: -1"))
    run = _demo(["--scene", str(bad), "--out", str(tmp_path / "o")], ros_env, timeout=60)
    assert run.returncode == 2
    assert "scene key 'material.density': got -1" in run.stderr
    assert "Traceback" not in run.stderr
