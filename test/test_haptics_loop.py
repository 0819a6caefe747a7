"""The closed loop of a hand, a haptic device and the simulation, run offline on simulated
time (``surgical_cut.haptics.closed_loop``), where rendering between frames is known to fail:
stiff tissue against a stiff hand, a tool slipping off the block's edge, a cut that frees
the piece under the tool, a frame that takes five frames' time, a 2 kHz pose stream and a
contact lost inside one frame; and the local model against the zero-order hold on the same
press.

Every run asserts the same four things (``_check``): every force and position finite; the
loop passive within a stated tolerance (``work_in`` <= twice the most energy any frame's
contact, as rendered, and the cutting proxy store: (f0 . n)^2 / (2 k) at the contact's own
k, times cap / k where k is above the renderer's cap (which scales f0 and k alike and keeps
the separation point), plus (cut^2 + slide^2) / (2 k_proxy). A passive loop that ends out
of contact gives the device no energy; but a frame's model reaches the renderer one frame
late and is rendered for a frame, and each frame of that latency can hand back at most what
the contact stored, once);
the largest tick-to-tick jump of the force below a bound in N; and an oscillation that dies
out (the device's RMS speed over the last 100 ms at most a quarter of the 100 ms after the
script's last move: the hand's damper alone takes a free device down by exp(-c t / 2m) =
exp(-3.75) over the 0.2 s (or more) between the windows' middles).

The scenes are the default block with 10 mm phyxels clamped by 6 mm slabs (48 phyxels, a
few ms a frame; ``clamped_coarse_scene``); the tool is a vertical blade pushing with its tip
on the top phyxel at (5, 5) mm, a contact of about 130 to 260 N/m and 0.3 to 0.5 N on the
default tissue. The file takes about 13 s on a 2-core CPU."""

import numpy as np
import pytest
import yaml

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.haptics import (HandScript, HapticDevice, HapticRenderer, closed_loop,
                                  press_cut_withdraw)
from surgical_cut.haptics.renderer import DEFAULT_MAX_STIFFNESS

UP = np.array([0.0, 0.0, 1.0])
TOP = np.array([0.005, 0.005, 0.01])  # [m] the block's upper face above a top phyxel
FRAME_TICKS = 17  # the loop's default: a frame every 17 ms at 1 kHz
#: [N] the largest tick-to-tick jump allowed on the default tissue: a quarter of the press's
#: 0.4 N. The hold renderer steps by each frame's change, 0.46 N on the same press
#: (test_the_local_model_jumps_less_than_the_hold); the local model's largest measured
#: here are 0.020 to 0.047 N, but for the slow frames' 0.114 N at a contact's separation
#: (test_a_frame_that_takes_five_frames_time_never_jumps).
JUMP = 0.1


def clamped_coarse_scene(**material) -> dict:
    """The default block with 10 mm phyxels, clamped by 6 mm slabs at its x ends (the
    ``coarse_scene`` fixture's 3 mm slabs hold none of these phyxels: that block falls)."""
    data = yaml.safe_load(default_scene_path().read_text())
    data["resolution"]["phyxel_spacing"] = 0.01
    data["fixed_region"]["depth"] = 0.006
    data["material"].update(material)
    return data


def piecewise(times, stations) -> HandScript:
    """The hand's target through ``stations`` [m] (S, 3) at ``times`` [s] (S,), linearly."""
    times, stations = np.asarray(times, float), np.asarray(stations, float)
    return HandScript(float(times[-1]), lambda t: np.array(
        [np.interp(t, times, stations[:, i]) for i in range(3)]))


def press_hold_lift(depth=0.003, at=TOP, down=0.3, hold=0.5, lift=0.3, rest=0.3):
    """From 5 mm above ``at`` down ``depth`` [m] below it, hold, back up, rest; with the
    times [s] its phases start at."""
    at = np.asarray(at, float)
    above, pressed = at + 0.005 * UP, at - depth * UP
    times = np.cumsum([0.0, down, hold, lift, rest])
    return piecewise(times, [above, pressed, pressed, above, above]), times


class RecordingRenderer(HapticRenderer):
    """A renderer that keeps every frame's model it is given."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.models = []

    def update(self, model):
        self.models.append(model)
        super().update(model)


def run_loop(data, script, mode="local", frame_ticks=FRAME_TICKS, before_frame=None,
             **device):
    """One closed loop on a fresh simulation of ``data``, its body first settled under
    gravity for 20 frames; ``before_frame(sim, device)`` runs before each of the loop's
    frames. Returns the trace, the frames' models, the simulation and the device."""
    sim = Simulation(load_scene(data), device="cpu")
    for _ in range(20):
        sim.step(1 / 60)
    dev = HapticDevice(script, **device)
    if before_frame is not None:
        step = sim.step

        def stepping(dt):
            before_frame(sim, dev)
            return step(dt)

        sim.step = stepping
    renderer = RecordingRenderer(mode)
    trace = closed_loop(sim, renderer, dev, frame_ticks)
    return trace, renderer.models, sim, dev


def stored_energy(models, cap=DEFAULT_MAX_STIFFNESS) -> float:
    """[J] the most any frame's contact stored as rendered, (f0 . n)^2 / (2 k) at its own
    stiffness, times cap / k where k is above the cap (rendered as the cap with f0 scaled
    by cap / k: ((f0 . n) cap / k)^2 / (2 cap)), plus the most the cutting proxy holds,
    (cut^2 + slide^2) / (2 cap)."""
    contact = max(((m.force @ m.normal) ** 2 / (2 * m.stiffness) * min(1.0, cap / m.stiffness)
                   for m in models if m.in_contact and m.stiffness > 0), default=0.0)
    cut = max(((m.cut_limit ** 2 + m.slide_limit ** 2) / (2 * cap) for m in models),
              default=0.0)
    return contact + cut


def rms_speed(trace, t0, t1) -> float:
    """[m/s] the device's RMS speed over ticks in [t0, t1)."""
    v = np.diff(trace.positions, axis=0) / np.diff(trace.times)[:, None]
    t = trace.times[1:]
    sel = (t >= t0) & (t < t1)
    assert sel.sum() >= 50
    return float(np.sqrt(np.mean(np.sum(v[sel] ** 2, axis=1))))


def _check(trace, models, *, jump, settled_from):
    """The four checks of every run (see the module's docstring): ``jump`` [N] the bound of
    the largest jump (None: checked apart); ``settled_from`` [s] when the script's last move
    ended (the device's oscillation over [settled_from, +0.1) against the run's last
    100 ms)."""
    assert trace.finite
    bound = 2.0 * stored_energy(models)
    assert trace.work_in <= bound, (trace.work_in, bound)
    if jump is not None:
        assert trace.largest_jump < jump, trace.largest_jump
    end = trace.times[-1]
    early, late = rms_speed(trace, settled_from, settled_from + 0.1), rms_speed(trace, end - 0.1,
                                                                                end + 1e-9)
    assert late <= 0.25 * early, (early, late)


# -- where rendering between frames fails ---------------------------------------------------

def test_stiff_tissue_against_a_stiff_hand():
    """1 MPa tissue (its contact 17 to 23.6 kN/m, rendered at the 1 kN/m cap with f0 scaled
    by the same ratio) pressed 2 mm by a hand of 5 kN/m (10 N of push at 2 mm). The frames
    reach 34 N; rendered, at most 2.0 N. What the rendered contact stores,
    (f0 . n)^2 cap / (2 k^2), is at most 1.8 mJ, so the bound is 3.7 mJ (the frames' own
    (f0 . n)^2 / (2 k) would be 26 mJ). The jump: a quarter of the 2 N rendered, 0.5 N, as
    ``JUMP`` is of the default press. The largest measured, 0.114 N a tick for 16 ticks
    from 0.323 s, is a lost contact fading out: a frame with no contact (the blade's tip
    taken for piercing) after one rendered at 1.9 N, faded over the ramp's 16.7 ticks.
    Measured: finite, -3.1 mJ rendered into the device (it takes energy out), the
    oscillation 0.022 of its start."""
    script, times = press_hold_lift(depth=0.002)
    trace, models, _, _ = run_loop(clamped_coarse_scene(youngs_modulus=1e6), script,
                                   hand_stiffness=5000.0)
    assert any(m.in_contact and m.stiffness > DEFAULT_MAX_STIFFNESS for m in models)
    assert np.linalg.norm(trace.forces, axis=1).max() <= max(  # every contact capped, scaled
        min(1.0, DEFAULT_MAX_STIFFNESS / m.stiffness)
        * (np.linalg.norm(m.force) + m.stiffness * 0.004) + np.hypot(m.cut_limit, m.slide_limit)
        for m in models if m.in_contact)  # (4 mm: more than the device goes in; the drag)
    _check(trace, models, jump=0.5, settled_from=times[3])


def test_the_tool_slipping_off_the_blocks_edge():
    """Pressed 3 mm onto the top phyxel next to the +y face (at y = 15 mm, the face at
    20 mm), then drawn 20 mm sideways in 0.2 s: the hand still presses down, the block is no
    longer under the blade (a sideways blade pushes nothing), the device drops beside it."""
    at = np.array([0.005, 0.015, 0.01])
    above, pressed = at + 0.005 * UP, at - 0.003 * UP
    off = pressed + 0.02 * np.array([0.0, 1.0, 0.0])
    times = np.cumsum([0.0, 0.3, 0.3, 0.2, 0.4])
    trace, models, _, _ = run_loop(clamped_coarse_scene(),
                                   piecewise(times, [above, pressed, pressed, off, off]))
    pressing = [m for m in models if m.stamp_s < times[2]]
    assert any(m.in_contact for m in pressing)
    assert not any(m.in_contact for m in models if m.stamp_s > times[3])
    x = trace.positions[-1]
    assert x[1] > 0.03 and x[2] < at[2]  # beside the block, below its top face: off the edge
    _check(trace, models, jump=JUMP, settled_from=times[3])


def test_a_cut_that_frees_the_piece_under_the_tool():
    """Pressed 3 mm onto the block's middle, and in the middle of the hold two planes at
    x = -10 and +10 mm cut the middle piece free (``Simulation.cut`` between two frames: a
    blade's sweep at 10 mm phyxels leaves the long pairs' bonds partly visible at the
    block's faces); it falls away under the tool and the hand drops the device after it."""
    big = 0.2

    def plane(x):
        a, b, c, d = [x, -big, -big], [x, big, -big], [x, big, big], [x, -big, big]
        return [[a, b, c], [a, c, d]]

    planes = np.array(plane(-0.01) + plane(0.01))
    script, times = press_hold_lift(depth=0.003, hold=0.5)
    t_cut = times[1] + 0.2
    cut = {}

    def cut_mid_hold(sim, dev):
        if not cut and dev.time >= t_cut:
            cut["pieces"] = sim.cut(planes).pieces

    trace, models, sim, _ = run_loop(clamped_coarse_scene(), script, before_frame=cut_mid_hold)
    assert cut["pieces"].pieces == 3 and cut["pieces"].free_pieces == 1
    assert any(m.in_contact for m in models if times[1] < m.stamp_s < t_cut)
    assert not any(m.in_contact for m in models if m.stamp_s > t_cut + 0.1)
    rest, x = sim.body.model.rest.numpy(), sim.body.state.x.numpy()
    assert (x - rest)[np.abs(rest[:, 0]) < 0.01, 2].mean() < -0.05  # [m] the piece fell
    _check(trace, models, jump=JUMP, settled_from=times[3])


@pytest.fixture(scope="module")
def five_frames():
    """The press of 3 mm with a frame every 85 ticks: the trace, the models, the script's
    phase times."""
    script, times = press_hold_lift(depth=0.003)
    trace, models, _, _ = run_loop(clamped_coarse_scene(), script, frame_ticks=85)
    return trace, models, times


def test_a_frame_that_takes_five_frames_time(five_frames):
    """A frame every 85 ticks (85 ms, stepped as 6 implicit steps) against the default 17:
    the local model goes on answering the device's motion between them (the force over a
    frame in contact is not held) and stays bounded: never above a frame's force plus its
    stiffness over the press's 3 mm. (The contact itself comes and goes in the hold: the
    blade's tip, 2 mm into the rest shape, is taken for piercing in some frames.) At every
    frame's update the force moves by less than ``JUMP`` (measured 0.029 N at most); the
    largest jump of the run is elsewhere (the next test)."""
    trace, models, times = five_frames
    assert trace.frames == len(trace.times) // 85
    contact = [k for k, m in enumerate(models)  # frames in contact while the press holds
               if m.in_contact and m.stiffness > 0 and m.stamp_s < times[2]]
    assert len(contact) >= 3
    for k in contact:  # model k is rendered over ticks 85 (k + 2) to 85 (k + 3)
        rendered = trace.forces[85 * (k + 2):85 * (k + 3)]
        assert np.ptp(rendered, axis=0).max() > 1e-4  # [N] live, not a hold
    bound = max(min(1.0, DEFAULT_MAX_STIFFNESS / m.stiffness)
                * (np.linalg.norm(m.force) + m.stiffness * 0.003)
                for m in models if m.in_contact)
    assert np.linalg.norm(trace.forces, axis=1).max() <= bound  # measured 0.42 N, bound 0.86
    first = np.arange(85, len(trace.forces), 85)  # the first tick of each update's model
    at_update = np.linalg.norm(trace.forces[first] - trace.forces[first - 1], axis=1)
    assert at_update.max() < JUMP, at_update.max()
    _check(trace, models, jump=None, settled_from=times[3])


def test_a_frame_that_takes_five_frames_time_never_jumps(five_frames):
    trace, _, _ = five_frames
    assert trace.largest_jump < JUMP, trace.largest_jump


def test_a_pose_stream_at_2_khz():
    """The device at 2 kHz, a frame every 34 ticks (17 ms as before)."""
    script, times = press_hold_lift(depth=0.003)
    trace, models, _, dev = run_loop(clamped_coarse_scene(), script, frame_ticks=34,
                                     rate=2000.0)
    assert dev.dt == 0.0005 and len(trace.times) == pytest.approx(2000 * times[-1], abs=1)
    assert any(m.in_contact for m in models)
    _check(trace, models, jump=JUMP, settled_from=times[3])


def test_a_contact_lost_inside_one_frame():
    """Pressed 3 mm, the hand snaps 30 mm up in 5 ms: the device is out of the tissue's
    reach (the blade's tip pushes from z = 10.5 mm) within one frame of the snap, while the
    frame's model still holds the press."""
    above, pressed, high = TOP + 0.005 * UP, TOP - 0.003 * UP, TOP + 0.03 * UP
    times = np.cumsum([0.0, 0.3, 0.4, 0.005, 0.4])
    trace, models, _, _ = run_loop(clamped_coarse_scene(),
                                   piecewise(times, [above, pressed, pressed, high, high]))
    assert any(m.in_contact for m in models if times[1] < m.stamp_s < times[2])
    out = trace.times[(trace.times > times[2]) & (trace.positions[:, 2] > TOP[2] + 0.0005)][0]
    assert out - times[2] < FRAME_TICKS * 0.001  # [s] measured 10 ms
    # the snap ends at times[3] with the device still flying up at 0.7 m/s: its ringing is
    # compared from 0.1 s on, once it has reached the new target
    _check(trace, models, jump=JUMP, settled_from=times[3] + 0.1)


# -- the local model against the hold -------------------------------------------------------

@pytest.fixture(scope="module")
def press_and_cut():
    """The same scripted press (4 mm, 0.5 s hold) and 10 mm cut along +y at 20 mm/s, once
    with each renderer."""
    script = press_cut_withdraw(TOP, depth=0.004, cut=0.01)
    return {mode: run_loop(clamped_coarse_scene(), script, mode) for mode in ("local", "hold")}


def test_the_local_model_jumps_less_than_the_hold(press_and_cut):
    local, hold = press_and_cut["local"][0], press_and_cut["hold"][0]
    assert local.finite and hold.finite
    assert local.largest_jump < 0.5 * hold.largest_jump  # measured 0.047 N against 0.46 N


def test_while_cutting_the_local_model_drags_and_the_hold_renders_nothing(press_and_cut):
    """The cut (1.0 to 1.5 s by the script, the device some ms behind): the simulation lets a
    sideways blade push nothing, so the frames' force is 0 and the hold renders 0; the local
    model renders the cut's drag, J depth plus the sides' friction (0.75 N at 4 mm)."""
    local, hold = press_and_cut["local"][0], press_and_cut["hold"][0]
    cutting = (local.times > 1.1) & (local.times < 1.45)
    assert (np.linalg.norm(local.forces[cutting], axis=1) > 0.1).all()  # measured >= 0.51 N
    assert (np.linalg.norm(hold.forces[cutting], axis=1) == 0.0).all()
    models = press_and_cut["local"][1]
    assert max(m.cut_limit for m in models) > 0.5
