"""The haptic loop's pieces one at a time (``surgical_cut.haptics``): the frame's linearised
contact (``LocalModel``), the force of cutting (``cutting_limits``, ``CuttingProxy``), the
renderer between frames (``HapticRenderer``), the device on a hand's spring
(``HapticDevice``), and the frame's model as the simulation makes it (``Simulation.
local_model``: the direction the tissue pushes the tool and its stiffness along it, the
implicit system probed by ``ImplicitSolver.contact_response``).

Everything but the last section runs without a simulation; the last builds a few coarse
ones (48 phyxels, a few ms a frame on the CPU)."""

import threading

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.haptics import (CuttingProxy, HandScript, HapticDevice, HapticRenderer,
                                  LocalModel, LoopTrace, closed_loop, cutting_limits,
                                  press_cut_withdraw)
from surgical_cut.scene import SceneError

UP = np.array([0.0, 0.0, 1.0])
Q = (0.0, 0.0, 0.0, 1.0)  # a vertical blade, its tip at the tool origin


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _contact(force=1.0, normal=UP, stiffness=200.0, position=(0.0, 0.0, 0.0), **kw):
    """A frame's model pushing the tool with ``force`` [N] along ``normal``. (The simulation's
    normal is the push of the phyxels held on the tool in the frame's last step, its force
    the whole frame's: on a still press they agree to 1e-6 degrees, in slow frames of a
    moving one to 20.)"""
    n = _unit(normal)
    return LocalModel(position=np.asarray(position, np.float64), force=force * n, normal=n,
                      stiffness=stiffness, **kw)


finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
direction = vec3.filter(lambda v: np.linalg.norm(v) > 1e-3).map(_unit)


# -- LocalModel.contact_force ---------------------------------------------------------------

def test_contact_force_is_the_frames_force_at_its_tool_position():
    m = LocalModel(position=np.array([0.01, -0.02, 0.03]), force=np.array([0.1, 0.2, 0.5]),
                   normal=_unit([0.1, 0.2, 0.5]), stiffness=300.0)
    np.testing.assert_array_equal(m.contact_force(m.position), m.force)


def test_contact_force_falls_along_the_normal_with_slope_minus_k_and_not_across_it():
    m = _contact(force=0.6, normal=[0.0, 0.6, 0.8], stiffness=250.0, position=[0.0, 0.0, 0.01])
    for s in (-0.004, -0.001, 0.0, 0.001, 0.002):  # [m] along n (inside the 2.4 mm to let go)
        f = m.contact_force(m.position + s * m.normal)
        np.testing.assert_allclose(f, m.force - 250.0 * s * m.normal, atol=1e-15)
    across = np.cross(m.normal, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(m.contact_force(m.position + 0.05 * across), m.force, atol=1e-15)


def test_contact_force_is_zero_once_the_tool_is_out_past_the_separation_point():
    m = _contact(force=0.5, stiffness=100.0)  # lets go 5 mm out along n
    assert m.contact_force(m.position + 0.0049 * UP) @ UP > 0.0
    for s in (0.005, 0.0051, 0.01, 1.0):
        np.testing.assert_array_equal(m.contact_force(m.position + s * UP), np.zeros(3))


@settings(max_examples=300, deadline=None)
@given(force=vec3, normal=direction, stiffness=st.floats(0.0, 1e5), x=vec3,
       cap=st.floats(0.0, 1e5))
def test_contact_force_never_pulls_the_tool_in(force, normal, stiffness, x, cap):
    """Whatever the model (even a force not along its normal) and wherever the tool is."""
    m = LocalModel(force=force, normal=normal, stiffness=stiffness)
    assert m.contact_force(0.01 * x) @ normal >= 0.0
    assert m.contact_force(0.01 * x, stiffness_cap=cap) @ normal >= 0.0


def test_the_contact_force_goes_to_zero_at_the_separation_point_also_across_its_normal():
    """f0 20 degrees off n (what a slow frame of a moving press gives): the force tends to 0
    as the tool reaches the point where the contact lets go, with no step there."""
    n = UP
    f0 = 0.32 * _unit([np.sin(np.radians(20.0)), 0.0, np.cos(np.radians(20.0))])
    m = LocalModel(force=f0, normal=n, stiffness=133.0)
    s_end = float(f0 @ n) / 133.0  # [m] 2.26 mm out along n
    assert not m.contact_force(m.position + (s_end + 1e-7) * n).any()
    assert np.linalg.norm(m.contact_force(m.position + (s_end - 1e-7) * n)) < 1e-3  # got 0.11


def test_a_model_without_contact_gives_no_contact_force():
    empty = LocalModel()
    assert not empty.in_contact
    np.testing.assert_array_equal(empty.contact_force(np.array([0.0, 0.0, -0.01])), np.zeros(3))
    # a force with no normal is no contact either (what the explicit integrator's frame
    # reports is held by the renderer's "hold" mode, not made a spring)
    stray = LocalModel(force=np.array([0.0, 0.0, 2.0]))
    assert not stray.in_contact
    np.testing.assert_array_equal(stray.contact_force(np.zeros(3)), np.zeros(3))


def test_the_stiffness_cap_scales_f0_and_keeps_the_separation_point():
    """k = 5000 N/m capped at 1000: rendered as 1000 N/m with f0 scaled by 1000 / 5000, so
    the contact still ends (f0 . n) / k = 0.4 mm out, only softer, and stores a fifth of
    the frame's (f0 . n)^2 / (2 k) = 0.4 mJ."""
    m = _contact(force=2.0, stiffness=5000.0)
    capped = lambda s: m.contact_force(m.position + s * UP, stiffness_cap=1000.0)  # noqa: E731
    np.testing.assert_allclose(capped(0.0), 0.4 * UP, rtol=1e-12)  # f0 / 5
    np.testing.assert_allclose(capped(-0.001), (0.4 + 1000.0 * 0.001) * UP, rtol=1e-12)
    assert capped(0.0004 - 1e-9) @ UP > 0.0  # it lets go where the frame's contact does
    np.testing.assert_array_equal(capped(0.0004 + 1e-9), np.zeros(3))
    uncapped = lambda s: m.contact_force(m.position + s * UP)  # noqa: E731
    np.testing.assert_allclose(uncapped(-0.001), (2.0 + 5000.0 * 0.001) * UP, rtol=1e-12)
    assert uncapped(0.0004 - 1e-9) @ UP > 0.0 and not uncapped(0.0004 + 1e-9).any()
    np.testing.assert_allclose(m.contact_force(m.position - 0.001 * UP, stiffness_cap=1e9),
                               (2.0 + 5.0) * UP, rtol=1e-12)  # a cap above k: k and f0
    # the energy the tool takes out from x0 to the separation point
    s = np.linspace(0.0, 0.0004, 4001)
    work = lambda f: float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s)))  # noqa: E731
    e_capped = work(np.array([capped(v) @ UP for v in s]))
    e_frame = work(np.array([uncapped(v) @ UP for v in s]))
    assert e_frame == pytest.approx(2.0 ** 2 / (2 * 5000.0), rel=1e-6)
    assert e_capped == pytest.approx(0.2 * e_frame, rel=1e-6)


@settings(max_examples=300, deadline=None)
@given(force=vec3, normal=direction, stiffness=st.floats(0.0, 1e5), x=vec3,
       cap=st.floats(1.0, 1e5))
def test_a_capped_contact_is_the_frames_scaled_by_cap_over_k(force, normal, stiffness, x, cap):
    """Wherever the tool is: the same separation point, the same direction, cap / k of the
    force (so never more force and never more stored energy than the frame's)."""
    m = LocalModel(force=force, normal=normal, stiffness=stiffness)
    scale = min(1.0, cap / stiffness) if stiffness > 0 else 1.0
    np.testing.assert_allclose(m.contact_force(0.01 * x, stiffness_cap=cap),
                               scale * m.contact_force(0.01 * x), rtol=1e-9, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(force=vec3.filter(lambda v: np.linalg.norm(v) > 1e-3), torque=vec3)
def test_the_lever_reproduces_the_torque_across_the_force(force, torque):
    m = LocalModel(force=force, torque=0.01 * torque, normal=_unit(force), stiffness=100.0)
    f_hat = _unit(force)
    across = m.torque - (m.torque @ f_hat) * f_hat
    np.testing.assert_allclose(np.cross(m.lever, m.force), across, atol=1e-12)
    assert abs(m.lever @ m.force) <= 1e-12 * max(1.0, np.linalg.norm(m.lever))  # nearest point


def test_the_lever_of_no_force_is_the_origin():
    np.testing.assert_array_equal(LocalModel(torque=np.array([0.1, 0.0, 0.0])).lever, np.zeros(3))


# -- cutting_limits and the scene keys ------------------------------------------------------

def _scene_dict():
    return yaml.safe_load(default_scene_path().read_text())


def test_cutting_limits_are_fracture_plus_side_friction_across_and_the_friction_along():
    scene = load_scene(default_scene_path())
    m, tool = scene.material, scene.tool
    assert (m.fracture_toughness, tool.friction, tool.blade_thickness) == (190.0, 0.2, 0.0004)
    e_prime = m.youngs_modulus / (1.0 - m.poisson_ratio ** 2)
    for depth in (0.001, 0.004, 0.02):
        friction = tool.friction * e_prime * tool.blade_thickness * depth
        across, along = cutting_limits(scene, depth)
        assert across == pytest.approx(m.fracture_toughness * depth + friction, rel=1e-12)
        assert along == pytest.approx(friction, rel=1e-12)
    # the default scene at 4 mm: 0.76 N to cut, of which 4 mN is the sides' friction
    assert cutting_limits(scene, 0.004) == pytest.approx((0.76401254, 0.00401254), rel=1e-6)


def test_cutting_limits_read_the_scenes_keys():
    data = _scene_dict()
    data["material"].update(fracture_toughness=300.0, youngs_modulus=2e4, poisson_ratio=0.3)
    data["tool"].update(friction=0.5, blade_thickness=0.001)
    scene = load_scene(data)
    squeeze = 2e4 / (1 - 0.09) * 0.001 * 0.005
    assert cutting_limits(scene, 0.005) == pytest.approx((300.0 * 0.005 + 0.5 * squeeze,
                                                          0.5 * squeeze), rel=1e-12)
    data["material"]["fracture_toughness"] = 0.0  # allowed: friction only
    data["tool"]["friction"] = 0.0  # allowed: nothing along the blade
    assert cutting_limits(load_scene(data), 0.005) == (0.0, 0.0)


def test_cutting_limits_are_zero_at_depth_zero():
    assert cutting_limits(load_scene(default_scene_path()), 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("section, key, value", [
    ("material", "fracture_toughness", -1.0),
    ("material", "fracture_toughness", "hard"),
    ("tool", "friction", -0.1),
    ("tool", "friction", float("nan")),
    ("tool", "blade_thickness", 0.0),
    ("tool", "blade_thickness", -0.0004),
])
def test_scene_validation_rejects_bad_cutting_keys_naming_the_key(section, key, value):
    data = _scene_dict()
    data[section][key] = value
    with pytest.raises(SceneError, match=rf"'{section}\.{key}'") as err:
        load_scene(data)
    assert err.value.key == f"{section}.{key}"


# -- CuttingProxy ---------------------------------------------------------------------------

AXIS = UP  # the blade's axis
ACROSS = np.array([0.0, 1.0, 0.0])


def test_the_proxy_holds_below_the_limit_its_spring_growing_as_k_times_the_displacement():
    p = CuttingProxy(1000.0)
    x0 = np.array([0.0, 0.0, 0.005])
    np.testing.assert_array_equal(p.force(x0, AXIS, 0.8, 0.1), np.zeros(3))  # it grabs here
    for d in (0.0001, 0.0003, 0.0007):  # [m] the spring pulls back with 0.1 to 0.7 N < 0.8 N
        np.testing.assert_allclose(p.force(x0 + d * ACROSS, AXIS, 0.8, 0.1),
                                   -1000.0 * d * ACROSS, rtol=1e-12)
    for d in (0.00002, 0.00008):  # along the blade, below its 0.1 N of friction
        np.testing.assert_allclose(p.force(x0 + d * AXIS, AXIS, 0.8, 0.1),
                                   -1000.0 * d * AXIS, rtol=1e-9)


def test_the_proxy_slides_at_the_limit_across_and_along_the_blade_separately():
    p = CuttingProxy(1000.0)
    x0 = np.zeros(3)
    p.force(x0, AXIS, 0.8, 0.1)
    f = p.force(x0 + 0.002 * ACROSS, AXIS, 0.8, 0.1)  # 2 N of spring: it slides
    np.testing.assert_allclose(f, -0.8 * ACROSS, rtol=1e-12)
    f = p.force(x0 + 0.01 * ACROSS, AXIS, 0.8, 0.1)  # on through the tissue: still the limit
    np.testing.assert_allclose(f, -0.8 * ACROSS, rtol=1e-12)
    f = p.force(x0 + 0.0099 * ACROSS, AXIS, 0.8, 0.1)  # 0.1 mm back: it holds again
    np.testing.assert_allclose(f, -0.7 * ACROSS, rtol=1e-9)
    f = p.force(x0 + 0.0099 * ACROSS + 0.005 * AXIS, AXIS, 0.8, 0.1)  # pulled up the axis
    np.testing.assert_allclose(f @ AXIS, -0.1, rtol=1e-12)  # along: the friction, no more
    np.testing.assert_allclose(f - (f @ AXIS) * AXIS, -0.7 * ACROSS, rtol=1e-9)  # across: as was


@settings(max_examples=300, deadline=None)
@given(k=st.floats(10.0, 5000.0), axis=direction, cut=st.floats(0.0, 3.0),
       slide=st.floats(0.0, 1.0), scale=st.sampled_from([1e-5, 1e-4, 1e-3, 1e-2]),
       path=st.lists(vec3, min_size=2, max_size=40))
def test_the_proxy_never_gives_energy_over_a_closed_path(k, axis, cut, slide, scale, path):
    """The work the drag does on the blade over a closed path is <= 0, and the spring never
    holds more than (cut^2 + slide^2) / (2 k).

    The work is taken over each straight move with the force at both its ends (the
    trapezoid rule: exact for the spring while the proxy holds; what sliding loses it never
    gives back). A force held from the start of each move (a zero-order hold) would gain
    k dx^2 / 2 a move whatever it renders: that is the device's sampling, damped by the
    hand, not the proxy's."""
    xs = scale * np.vstack(path + [path[0]])
    proxy = CuttingProxy(k)
    forces = np.array([proxy.force(x, axis, cut, slide) for x in xs])
    mean = 0.5 * (forces[1:] + forces[:-1])
    work = float(np.sum(np.einsum("ij,ij->i", mean, np.diff(xs, axis=0))))
    assert work <= 1e-12
    assert (np.einsum("ij,ij->i", forces, forces) <= cut ** 2 + slide ** 2 + 1e-12).all()


def test_the_proxy_lets_go_when_both_limits_are_zero():
    p = CuttingProxy(1000.0)
    p.force(np.zeros(3), AXIS, 0.8, 0.1)
    assert np.linalg.norm(p.force(0.0005 * ACROSS, AXIS, 0.8, 0.1)) > 0.4
    np.testing.assert_array_equal(p.force(0.0005 * ACROSS, AXIS, 0.0, 0.0), np.zeros(3))
    # in again: it grabs where the blade is now, not where it was
    np.testing.assert_array_equal(p.force(0.001 * ACROSS, AXIS, 0.8, 0.1), np.zeros(3))
    p.reset()
    np.testing.assert_array_equal(p.force(0.003 * ACROSS, AXIS, 0.8, 0.1), np.zeros(3))


@pytest.mark.parametrize("k", [0.0, -1000.0, float("nan"), float("inf")])
def test_the_proxy_rejects_a_stiffness_that_is_not_positive_and_finite(k):
    with pytest.raises(ValueError, match="proxy stiffness"):
        CuttingProxy(k)


# -- HapticRenderer -------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"mode": "zoh"}, "mode must be one of local, hold"),
    ({"ramp_s": -0.001}, "ramp_s"),
    ({"ramp_s": float("nan")}, "ramp_s"),
    ({"max_stiffness": 0.0}, "max_stiffness must be a positive, finite"),
    ({"max_stiffness": -1000.0}, "max_stiffness must be a positive, finite"),
    ({"max_stiffness": float("nan")}, "max_stiffness must be a positive, finite"),
    ({"max_stiffness": float("inf")}, "max_stiffness must be a positive, finite"),
])
def test_the_renderer_rejects_an_unknown_mode_a_bad_ramp_or_a_bad_max_stiffness(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HapticRenderer(**kwargs)


def test_hold_returns_the_frames_force_and_torque_unchanged_wherever_the_tool_is():
    r = HapticRenderer("hold")
    m = _contact(force=0.4, normal=[0.1, 0.0, 1.0], stiffness=5000.0,
                 torque=np.array([0.001, -0.002, 0.0005]), depth=0.003, cut_limit=0.6,
                 slide_limit=0.01)
    r.update(m)
    for x, t in ((np.zeros(3), 0.0), (np.array([0.0, 0.02, -0.01]), 0.004), (UP, 1.0)):
        f, tau = r.wrench(x, t)
        np.testing.assert_array_equal(f, m.force)
        np.testing.assert_array_equal(tau, m.torque)
    f += 1.0  # a copy: the model is not the caller's to change
    np.testing.assert_array_equal(r.model.force, 0.4 * _unit([0.1, 0.0, 1.0]))


def test_local_renders_the_contact_and_its_torque_about_the_lever():
    r = HapticRenderer("local", ramp_s=0.0)
    m = _contact(force=0.5, normal=[0.0, 0.6, 0.8], stiffness=400.0,
                 torque=np.array([0.002, 0.0, -0.001]))
    r.update(m)
    f, tau = r.wrench(m.position, 0.0)
    np.testing.assert_allclose(f, m.force, atol=1e-15)
    f_hat = m.normal
    np.testing.assert_allclose(tau, m.torque - (m.torque @ f_hat) * f_hat, atol=1e-15)
    f, tau = r.wrench(m.position - 0.001 * m.normal, 0.001)  # 1 mm in: 0.4 N more
    np.testing.assert_allclose(f, 0.9 * m.normal, rtol=1e-12)
    np.testing.assert_allclose(tau, np.cross(m.lever, f), atol=1e-15)


def test_local_renders_a_contact_stiffer_than_max_stiffness_capped_and_scaled():
    """k = 4000 N/m against the renderer's 1000: f0 and k both a quarter, torque with them."""
    r = HapticRenderer("local", ramp_s=0.0, max_stiffness=1000.0)
    m = _contact(force=0.5, normal=[0.0, 0.6, 0.8], stiffness=4000.0,
                 torque=np.array([0.002, 0.0, -0.001]))
    r.update(m)
    f, tau = r.wrench(m.position, 0.0)
    np.testing.assert_allclose(f, 0.125 * m.normal, rtol=1e-12)
    np.testing.assert_allclose(tau, 0.25 * (m.torque - (m.torque @ m.normal) * m.normal),
                               atol=1e-15)
    f, _ = r.wrench(m.position - 0.001 * m.normal, 0.001)  # 1 mm in: 1000 N/m, 1 N more
    np.testing.assert_allclose(f, 1.125 * m.normal, rtol=1e-12)
    f, _ = r.wrench(m.position + 0.000124 * m.normal, 0.002)  # it lets go 0.125 mm out
    assert f @ m.normal > 0.0
    np.testing.assert_array_equal(r.wrench(m.position + 0.000126 * m.normal, 0.003)[0],
                                  np.zeros(3))


def test_local_fades_a_new_models_change_in_over_ramp_s_by_the_poses_stamps():
    ramp = 0.01
    r = HapticRenderer("local", ramp_s=ramp)
    old = _contact(force=0.8, stiffness=200.0, position=[0.0, 0.0, 0.004])
    new = _contact(force=0.3, stiffness=150.0, position=[0.0, 0.0, 0.003])
    x = np.array([0.0, 0.0, 0.0035])
    f_old, f_new = old.contact_force(x), new.contact_force(x)  # 0.9 N and 0.225 N, up
    r.update(old)
    np.testing.assert_allclose(r.wrench(x, 2.0)[0], f_old)
    r.update(new)  # the fade starts at the last pose's stamp, 2.0 s
    for t in (2.0, 2.001, 2.0025, 2.005, 2.0075, 2.0099, 2.01, 2.02, 3.0):
        w = float(np.clip((2.0 + ramp - t) / ramp, 0.0, 1.0))
        np.testing.assert_allclose(r.wrench(x, t)[0], w * f_old + (1 - w) * f_new, atol=1e-12)
    np.testing.assert_allclose(r.wrench(x, 2.0)[0], f_old)  # by stamp, not by call


def test_local_blends_the_cutting_limits_over_the_fade():
    r = HapticRenderer("local", ramp_s=0.01)
    r.update(LocalModel(blade_axis=UP, depth=0.004, cut_limit=1.0, slide_limit=0.0))
    r.wrench(np.zeros(3), 0.0)  # the proxy grabs here
    r.update(LocalModel(blade_axis=UP, depth=0.001, cut_limit=0.2, slide_limit=0.0))
    far = 0.1 * ACROSS  # far enough to slide at whatever the limit is
    assert np.linalg.norm(r.wrench(far, 0.005)[0]) == pytest.approx(0.6, rel=1e-12)
    assert np.linalg.norm(r.wrench(far, 0.01)[0]) == pytest.approx(0.2, rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(f_old=st.floats(0.0, 2.0), n_old=direction, k_old=st.floats(0.0, 5000.0),
       f_new=st.floats(0.0, 2.0), n_new=direction, k_new=st.floats(0.0, 5000.0),
       x_update=vec3, x=vec3, dt=st.floats(0.0, 0.02))
def test_the_fade_never_pulls_the_tool_into_the_new_contact(f_old, n_old, k_old, f_new, n_new,
                                                            k_new, x_update, x, dt):
    r = HapticRenderer("local", ramp_s=0.01)
    r.update(_contact(force=f_old, normal=n_old, stiffness=k_old))
    r.wrench(0.005 * x_update, 0.0)
    new = _contact(force=f_new, normal=n_new, stiffness=k_new)
    r.update(new)
    force = r.wrench(0.005 * x, dt)[0]
    assert force @ new.normal >= -1e-12 * max(1.0, np.linalg.norm(force))  # round-off only


@settings(max_examples=300, deadline=None)
@given(f_old=st.floats(0.0, 2.0), n_old=direction, k_old=st.floats(1.0, 5000.0),
       f_new=st.floats(0.0, 2.0), n_new=direction, k_new=st.floats(1.0, 5000.0),
       new_in_contact=st.booleans(), x=vec3)
def test_a_new_model_starts_from_what_was_rendered_less_only_its_pull(
        f_old, n_old, k_old, f_new, n_new, k_new, new_in_contact, x):
    """At the pose and stamp of the last wrench, the first wrench of a new model is the last
    one rendered, less its component pulling into the new contact (if any): the rest of it
    is kept, so an update jumps by that component at most."""
    r = HapticRenderer("local", ramp_s=0.01)
    r.update(_contact(force=f_old, normal=n_old, stiffness=k_old))
    at = 0.005 * x
    last = r.wrench(at, 0.0)[0]
    new = (_contact(force=f_new, normal=n_new, stiffness=k_new) if new_in_contact
           else LocalModel())
    r.update(new)
    want = last - min(0.0, float(last @ new.normal)) * new.normal
    np.testing.assert_allclose(r.wrench(at, 0.0)[0], want, rtol=0.0, atol=1e-10)


def test_reset_clears_the_model_the_fade_and_the_proxy():
    r = HapticRenderer("local", ramp_s=0.01)
    r.update(_contact(force=0.5, depth=0.004, cut_limit=0.8, slide_limit=0.01))
    r.wrench(np.zeros(3), 0.0)
    r.update(_contact(force=0.1))  # a fade under way
    assert np.linalg.norm(r.wrench(0.001 * ACROSS, 0.001)[0]) > 0.3
    r.reset()
    assert not r.model.in_contact and r.model.depth == 0.0
    m = _contact(force=0.3)
    r.update(m)  # no pose rendered since the reset: nothing to fade from
    np.testing.assert_allclose(r.wrench(m.position, 0.0025)[0], m.force)
    r.reset()
    for x, t in ((0.001 * ACROSS, 0.001), (0.003 * ACROSS, 0.002), (np.zeros(3), 0.0)):
        np.testing.assert_array_equal(r.wrench(x, t)[0], np.zeros(3))  # no fade, no proxy


def test_the_renderer_takes_updates_from_one_thread_while_another_renders():
    """A frame's thread updates, the haptic thread renders 10k wrenches: no exception, all
    finite. The render thread waits (on an event, not a clock) for an update in the middle
    of its run, so the two are seen to interleave."""
    r = HapticRenderer("local")
    models = [_contact(force=0.5, normal=[0.1, 0.0, 1.0], stiffness=400.0, depth=0.003,
                       cut_limit=0.6, slide_limit=0.01, torque=np.array([0.001, 0.0, 0.0])),
              _contact(force=0.2, normal=[0.0, -0.3, 1.0], stiffness=2500.0,
                       position=[0.0, 0.001, -0.001]),
              LocalModel()]
    errors, forces = [], []
    first, halfway, seen_halfway, done = (threading.Event() for _ in range(4))
    updates = [0]

    def frames():
        try:
            while not done.is_set():
                r.update(models[updates[0] % len(models)])
                updates[0] += 1
                first.set()
                if halfway.is_set():
                    seen_halfway.set()
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
            first.set()
            seen_halfway.set()

    def haptics():
        try:
            first.wait()
            rng = np.random.default_rng(1)
            for tick in range(10_000):
                if tick == 5_000:
                    halfway.set()
                    seen_halfway.wait()
                f, tau = r.wrench(0.003 * rng.standard_normal(3), 0.001 * tick)
                forces.append(np.concatenate([f, tau]))
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)
        finally:
            done.set()

    threads = [threading.Thread(target=frames), threading.Thread(target=haptics)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)  # a guard against a hang, not a wait for time to pass
    assert not any(t.is_alive() for t in threads)
    assert errors == []
    assert len(forces) == 10_000 and np.isfinite(forces).all()
    assert updates[0] >= 2


def test_a_lost_contact_never_fades_out_as_a_pull():
    """The tissue's push appears (a new, stronger model), the tool leaves it at once (the
    fade's sum would pull: rendered as 0), and the next frame has no contact. What fades out
    must be what was rendered: nothing, never a pull back toward the tissue."""
    r = HapticRenderer("local", ramp_s=0.01)
    r.wrench(np.zeros(3), 0.0)
    r.update(_contact(force=1.0, stiffness=500.0))  # lets go 2 mm above
    up = 0.004 * UP
    np.testing.assert_array_equal(r.wrench(up, 0.001)[0], np.zeros(3))  # rendered: nothing
    r.update(LocalModel(stamp_s=0.001, position=up))
    for t in (0.001, 0.003, 0.006, 0.012):  # (before the fix: -0.9, -0.72, -0.45, 0 N)
        np.testing.assert_array_equal(r.wrench(up, t)[0], np.zeros(3))


@pytest.mark.parametrize("new_normal, pull", [([0.5, 0.0, 1.0], False),
                                               ([0.95, 0.0, 0.2], True)])
def test_the_fade_starts_from_the_old_force_even_when_the_normal_turns(new_normal, pull):
    """At the update's stamp the rendered force is the old model's (the fade's start), also
    when the new frame's normal has turned (the stiff tissue's frames turn by 60 degrees and
    more: test/test_haptics_loop.py). Where the old force pulls along the new normal (the
    62 degree turn) only that part is taken off, 1.8 N of the 15.8: the rest is kept."""
    r = HapticRenderer("local", ramp_s=0.017)
    old = _contact(force=15.8, normal=[-1.0, 0.0, 3.0], stiffness=100.0)
    r.update(old)
    np.testing.assert_allclose(r.wrench(np.zeros(3), 0.0)[0], old.force)
    new = _contact(force=5.0, normal=new_normal, stiffness=100.0)
    r.update(new)
    inward = float(old.force @ new.normal)
    assert (inward < 0.0) == pull
    want = old.force - min(0.0, inward) * new.normal
    np.testing.assert_allclose(r.wrench(np.zeros(3), 0.0)[0], want, atol=1e-9)
    if pull:
        assert -inward == pytest.approx(1.8, abs=0.03)
    # then on to the new model's force over the ramp, never pulling
    for t in (0.004, 0.0085, 0.0127):
        assert r.wrench(np.zeros(3), t)[0] @ new.normal >= -1e-12
    np.testing.assert_allclose(r.wrench(np.zeros(3), 0.017)[0], new.force, atol=1e-12)


# -- HapticDevice, its script and the loop's trace ------------------------------------------

def _still(at=(0.0, 0.0, 0.0), duration=1.0):
    return HandScript(duration, lambda t: np.array(at, np.float64))


@pytest.mark.parametrize("kwargs, name", [
    ({"mass": 0.0}, "mass"), ({"mass": -0.08}, "mass"), ({"mass": float("nan")}, "mass"),
    ({"hand_stiffness": 0.0}, "hand_stiffness"), ({"hand_stiffness": float("inf")},
                                                  "hand_stiffness"),
    ({"rate": 0.0}, "rate"), ({"rate": -1000.0}, "rate"),
])
def test_the_device_rejects_a_mass_hand_stiffness_or_rate_that_is_not_positive(kwargs, name):
    with pytest.raises(ValueError, match=f"{name} must be a positive number"):
        HapticDevice(_still(), **kwargs)


@pytest.mark.parametrize("damping", [-0.1, float("nan"), float("inf"), float("-inf")])
def test_the_device_rejects_a_hand_damping_that_is_negative_or_not_finite(damping):
    with pytest.raises(ValueError, match="hand_damping must be a number >= 0"):
        HapticDevice(_still(), hand_damping=damping)


def test_the_device_takes_a_hand_without_damping():
    d = HapticDevice(HandScript(1.0, lambda t: np.array([0.0, 0.0, 0.01 if t > 0 else 0.0])),
                     hand_damping=0.0)
    for _ in range(200):  # an undamped spring: it swings about the target, no loss
        d.step(np.zeros(3))
    assert np.isfinite(d.position).all() and d.hand_damping == 0.0
    energy = 0.5 * d.mass * d.velocity @ d.velocity + 0.5 * d.hand_stiffness * (
        (d.position - [0.0, 0.0, 0.01]) @ (d.position - [0.0, 0.0, 0.01]))
    assert energy == pytest.approx(0.5 * 300.0 * 0.01 ** 2, rel=0.1)


def test_the_device_steps_a_spring_damper_to_the_target_by_semi_implicit_euler():
    d = HapticDevice(HandScript(1.0, lambda t: np.array([0.0, 0.0, 0.01 if t > 0 else 0.0])),
                     mass=0.1, hand_stiffness=200.0, hand_damping=2.0, rate=1000.0)
    np.testing.assert_array_equal(d.position, np.zeros(3))  # starts on the script's target
    d.step(np.zeros(3))  # the target at t = 0 is where it is: nothing moves
    np.testing.assert_array_equal(d.position, np.zeros(3))
    d.step(np.array([0.0, 0.0, 0.5]))  # t = 1 ms: 10 mm off target, 0.5 N pushing up
    v = 0.001 * (200.0 * 0.01 + 0.5) / 0.1
    np.testing.assert_allclose(d.velocity, [0.0, 0.0, v], rtol=1e-12)
    np.testing.assert_allclose(d.position, [0.0, 0.0, 0.001 * v], rtol=1e-12)
    assert d.time == pytest.approx(0.002)


def test_without_a_rendered_force_the_device_settles_on_a_held_target():
    """The default hand (300 N/m, 3 N s/m, 0.08 kg: damped at c / 2m = 19 /s) draws the
    device 20 mm in 0.1 s and holds: 2 s later it is on the target to a micrometre."""
    a, b = np.array([0.0, 0.0, 0.02]), np.array([0.0, 0.02, 0.0])
    script = HandScript(2.1, lambda t: a + min(t / 0.1, 1.0) * (b - a))
    d = HapticDevice(script)
    peak = 0.0
    while not d.done:
        d.step(np.zeros(3))
        peak = max(peak, float(np.linalg.norm(d.velocity)))
    assert d.time == pytest.approx(2.1, abs=1.5e-3) and peak > 0.1  # it went
    assert np.linalg.norm(d.position - b) < 1e-6 and np.linalg.norm(d.velocity) < 1e-4
    assert d.work_in == 0.0


def test_work_in_sums_the_rendered_force_times_each_step():
    d = HapticDevice(HandScript(1.0, lambda t: np.array([0.0, 0.01 * np.sin(20 * t), 0.0])))
    rng = np.random.default_rng(3)
    x, work = d.position.copy(), 0.0
    for _ in range(300):
        f = rng.normal(scale=0.5, size=3)
        x_next = d.step(f)
        work += float(f @ (x_next - x))
        x = x_next
    assert d.work_in == pytest.approx(work, rel=1e-12)
    d2 = HapticDevice(_still())
    f = np.array([0.2, -0.1, 0.4])
    for _ in range(100):
        d2.step(f)
    assert d2.work_in == pytest.approx(f @ d2.position, rel=1e-12)  # a constant force: F.dx


def test_press_cut_withdraw_follows_its_documented_stations():
    top = np.array([0.01, -0.01, 0.01])
    s = press_cut_withdraw(top, depth=0.004, cut=0.02, speed=0.02, approach=0.005)
    assert s.duration == pytest.approx(0.5 + 0.5 + 1.0 + 0.25 + 0.5)
    y = np.array([0.0, 1.0, 0.0])
    for t, want in ((0.0, top + 0.005 * UP), (0.5, top - 0.004 * UP), (1.0, top - 0.004 * UP),
                    (1.5, top - 0.004 * UP + 0.01 * y), (2.0, top - 0.004 * UP + 0.02 * y),
                    (2.25, top - 0.004 * UP + 0.02 * y), (2.75, top + 0.005 * UP + 0.02 * y)):
        np.testing.assert_allclose(s.target(t), want, atol=1e-15)
    assert s.quat_xyzw == Q


def test_the_loop_trace_reports_its_largest_jump_and_whether_it_is_finite():
    f = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.4], [0.0, 0.3, 0.3]])
    x = np.zeros((3, 3))
    trace = LoopTrace(np.arange(3.0), x, x, f, 0.0, 1)
    assert trace.largest_jump == pytest.approx(0.5) and trace.finite
    f[2, 0] = np.nan
    assert not LoopTrace(np.arange(3.0), x, x, f, 0.0, 1).finite
    assert LoopTrace(np.zeros(1), x[:1], x[:1], f[:1], 0.0, 0).largest_jump == 0.0


def test_the_loop_rejects_fewer_than_one_tick_a_frame():
    with pytest.raises(ValueError, match="frame_ticks"):
        closed_loop(None, HapticRenderer(), HapticDevice(_still()), frame_ticks=0)


# -- the frame's model: the implicit probe --------------------------------------------------

def clamped_coarse_scene(**material) -> dict:
    """The default block with 10 mm phyxels (48, a few ms a frame on the CPU), clamped by
    6 mm slabs at its x ends. (The ``coarse_scene`` fixture's 3 mm slabs hold none of these
    phyxels, whose outermost stand 5 mm in: that block falls freely, 0.9 m in half a
    second, and a tool never meets it.) Its top phyxels stand at z = 5 mm, the face at
    10 mm; a vertical blade's tip pushes from z = 10.5 mm down (its contact radius is the
    shaft's 1.5 mm plus half a spacing)."""
    data = _scene_dict()
    data["resolution"]["phyxel_spacing"] = 0.01
    data["fixed_region"]["depth"] = 0.006
    data["material"].update(material)
    return data


def _press(sim, to_z=0.007, frames=30, tick=1 / 960, frame_dt=1 / 60, at=(0.005, 0.005),
           after_frame=None):
    """Pushes a vertical blade's poses down onto the top phyxel at ``at`` [m] to ``to_z`` [m]
    (16 poses a frame) and holds it there; ``after_frame(sim)`` runs after each frame;
    returns the stats of every frame."""
    stats, t = [], sim.time
    zs = np.concatenate([np.linspace(0.016, to_z, 20), np.full(frames - 20, to_z)])
    for z in zs:
        for _ in range(16):
            t += tick
            sim.push_tool_pose(t, [at[0], at[1], z], Q)
        stats.append(sim.step(frame_dt))
        if after_frame is not None:
            after_frame(sim)
    return stats


@pytest.fixture(scope="module")
def pressed():
    sim = Simulation(load_scene(clamped_coarse_scene()), device="cpu")
    stats = _press(sim)
    return sim, stats


def test_a_pressed_tool_gets_a_positive_stiffness_along_the_push_of_the_held_phyxels(pressed):
    sim, stats = pressed
    assert stats[-1].solver.contacts > 0 and sum(s.solver.contacts > 0 for s in stats) >= 10
    m = sim.local_model()
    assert m.in_contact
    # [N/m] measured 144 (the 3-iteration probe; 104.7 converged, so 38 % above it here)
    assert 10.0 < m.stiffness < 1e4
    assert np.linalg.norm(m.normal) == pytest.approx(1.0, abs=1e-12)
    push, k = sim.body.contact_response()  # the same probe again: the same answer
    np.testing.assert_array_equal(m.normal, push)
    assert m.stiffness == k
    assert m.normal @ UP > 0.8  # the tissue below pushes the tool up (measured 0.89)
    # one phyxel held, at rest: the frame's force is along its push (measured 1e-6 degrees)
    assert m.force @ m.normal > 0.999 * np.linalg.norm(m.force)
    np.testing.assert_array_equal(m.force, stats[-1].solver.force)  # the frame's own force
    np.testing.assert_array_equal(m.torque, stats[-1].solver.torque)
    np.testing.assert_array_equal(m.position, sim.tool_pose.position)
    assert m.stamp_s == sim.tool_pose.stamp
    np.testing.assert_allclose(m.blade_axis, UP, atol=1e-12)
    assert (m.cut_limit, m.slide_limit) == cutting_limits(sim.scene, m.depth)


def test_the_probe_changes_nothing_the_simulation_does(monkeypatch):
    """The probe overwrites CG's work vectors after the frame: the next frames must not
    see it. A simulation whose frames are each probed four more times steps, bit for bit,
    as one that never probes, and every probe of a frame answers the same. (The blind one
    is the only monkeypatch here: no implicit frame in contact goes unprobed, and a
    reference that probes too would not see a probe that overwrites state the same way
    each time; its body answers as the explicit integrator's does.)"""
    probing = Simulation(load_scene(clamped_coarse_scene()), device="cpu")
    blind = Simulation(load_scene(clamped_coarse_scene()), device="cpu")
    monkeypatch.setattr(blind.body, "contact_response", lambda: (np.zeros(3), 0.0))
    answers = []
    a = _press(probing, after_frame=lambda sim: answers.append(
        [sim.body.contact_response() for _ in range(4)]))
    b = _press(blind)
    assert sum(s.solver.contacts > 0 for s in a) >= 10
    assert probing.local_model().stiffness > 0.0 and not blind.local_model().in_contact
    for frame in answers:
        for push, k in frame[1:]:
            np.testing.assert_array_equal(push, frame[0][0])
            assert k == frame[0][1]
    np.testing.assert_array_equal(probing.body.state.x.numpy(), blind.body.state.x.numpy())
    np.testing.assert_array_equal(probing.body.state.v.numpy(), blind.body.state.v.numpy())
    np.testing.assert_array_equal(a[-1].solver.force, b[-1].solver.force)


def test_the_explicit_integrators_frame_holds_its_force():
    """No system to probe (``contact_response`` is None): the model pushes along the frame's
    force with no stiffness, and both renderers hold that force until the next frame."""
    data = clamped_coarse_scene()
    data["solver"] = {"integrator": "explicit"}
    sim = Simulation(load_scene(data), device="cpu")
    stats = _press(sim)
    assert stats[-1].solver.contacts > 0
    assert sim.body.contact_response() is None
    m = sim.local_model()
    assert m.in_contact and m.stiffness == 0.0
    assert m.force @ UP > 0.0  # measured 0.26 N
    np.testing.assert_array_equal(m.force, stats[-1].solver.force)
    np.testing.assert_allclose(m.normal, m.force / np.linalg.norm(m.force))
    hold, local = HapticRenderer("hold"), HapticRenderer("local")
    hold.update(m)
    local.update(m)
    np.testing.assert_array_equal(hold.wrench(m.position, m.stamp_s)[0], m.force)
    deeper = m.position - 0.001 * m.normal
    np.testing.assert_allclose(local.wrench(deeper, m.stamp_s)[0], m.force)


def test_without_a_tool_the_model_is_empty():
    sim = Simulation(load_scene(clamped_coarse_scene()), device="cpu")

    def empty():
        m = sim.local_model()
        return (not m.in_contact and m.stiffness == 0.0 and m.depth == 0.0
                and not m.force.any() and (m.cut_limit, m.slide_limit) == (0.0, 0.0))

    assert empty()  # before any frame
    for _ in range(3):
        assert "haptics" not in sim.step(1 / 60).timings  # no model made, none timed
        assert empty()
    stats = _press(sim, frames=22)
    assert sim.local_model().in_contact and all("haptics" in s.timings for s in stats)
    sim.reset()
    assert empty()
    assert "haptics" not in sim.step(1 / 60).timings
    assert empty()


def _drawn_back(by, frame_dt=0.017):
    """Pressed 3 mm for 10 frames of 17 ms (two 8.5 ms implicit steps each: a 17-tick frame
    at 1 kHz), then drawn back ``by`` [m] in one frame of ``frame_dt`` [s] (poses at 960 Hz
    all through it; its steps see the tool blended from the frame's start to its end);
    returns the simulation and that frame's stats."""
    sim = Simulation(load_scene(clamped_coarse_scene()), device="cpu")
    _press(sim, to_z=0.007, frames=30, frame_dt=0.017)
    t = sim.time
    poses = round(frame_dt * 960)
    for k in range(poses):
        t += 1 / 960
        sim.push_tool_pose(t, [0.005, 0.005, 0.007 + by * (k + 1) / poses], Q)
    return sim, sim.step(frame_dt)


def test_a_pulling_frame_gets_no_contact():
    """Drawn back 4 mm in a frame: its last step still holds two phyxels on the tool (the
    implicit contact's margin), their push is up and stiff, but the frame's force pulls
    the tool down, into the tissue: the model has no contact (before, its normal was the
    force's direction, a 'push' into the tissue)."""
    sim, stats = _drawn_back(0.004)
    assert stats.solver.contacts > 0  # measured 2
    push, k = sim.body.contact_response()
    assert k > 0.0 and push @ UP > 0.99  # measured 243 N/m, straight up
    assert stats.solver.force @ push < 0.0  # measured -0.015 N
    m = sim.local_model()
    assert not m.in_contact and m.stiffness == 0.0
    np.testing.assert_array_equal(m.force, stats.solver.force)  # the frame's force, kept
    r = HapticRenderer("local")
    r.update(m)
    np.testing.assert_array_equal(r.wrench(m.position - 0.002 * UP, m.stamp_s)[0], np.zeros(3))


def test_a_frame_whose_last_step_held_nothing_gets_no_contact():
    """Drawn back 7 mm in a 34 ms frame (three implicit steps): its first steps held a
    phyxel, its last none. (A held phyxel follows the tool while it stays within the
    contact's margin: in a 17 ms frame this block holds to the last step when drawn back
    5.5 mm and lets go in the first at 5.6 mm.)"""
    sim, stats = _drawn_back(0.007, frame_dt=0.034)
    assert stats.solver.contacts > 0  # measured: 2 contacts, f = (0.006, -0.015, -0.039) N
    push, k = sim.body.contact_response()
    np.testing.assert_array_equal(push, np.zeros(3))
    assert k == 0.0 and not sim.local_model().in_contact
