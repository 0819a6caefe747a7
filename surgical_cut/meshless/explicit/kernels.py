"""Warp kernels of the explicit solver: the symplectic-Euler substep and the Gershgorin
bound of the stiffness that the substep length follows after cuts.

Forward-only kernels (no adjoints): they mutate locals in loops.
"""

from __future__ import annotations

import warp as wp

from ..contact import compute_speed_clamp, compute_tool_contact
from ..control import ToolCapsule
from ..mls_kernels import compute_row_weight_norm

wp.set_module_options({"enable_backward": False})


@wp.kernel
def integrate_phyxels(x_in: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3),
                      mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                      own_force: wp.array(dtype=wp.vec3), pair_force: wp.array(dtype=wp.vec3),
                      rev_base: wp.array(dtype=wp.int32), rev_degree: wp.array(dtype=wp.int32),
                      stride: int, rev_edge: wp.array(dtype=wp.int32),
                      gravity: wp.vec3, damping: float, dt: float, speed_limit: float,
                      tool: wp.array(dtype=ToolCapsule), alpha: float,
                      x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                      wrench: wp.array(dtype=wp.vec3), counters: wp.array(dtype=wp.int32)):
    """One symplectic-Euler substep of a phyxel, with tool contact.

    The elastic force on ``j`` is its own term minus the pair forces of the rows that list it
    (reverse CSR: ``rev_edge`` in edge order), a sum in a fixed order (bit-reproducible runs).
    Damping is implicit (``v / (1 + c dt)``). Speeds above ``speed_limit`` [m/s] are clamped
    and counted in ``counters[1]``.

    ``tool[0]`` is the tool's capsule over the frame (``ToolCapsule``; radius 0: no
    contact); this substep sees it blended at ``alpha`` between the frame's start and end.
    A phyxel inside the capsule is moved onto its surface with a
    velocity that matches; the impulse, with the sign of the tissue's push on the tool, is
    summed into ``wrench`` (force impulse [N s], torque impulse about the tool origin [N m s])
    and ``counters[2]`` counts contacts.
    """
    j = wp.tid()
    if fixed[j] != 0:
        x_out[j] = x_in[j]
        v_out[j] = wp.vec3(0.0)
        return
    m = mass[j]
    force = m * gravity + own_force[j]
    for slot in range(rev_degree[j]):
        force -= pair_force[rev_edge[rev_base[j] + slot * stride]]
    v = compute_speed_clamp((v_in[j] + (dt / m) * force) / (1.0 + damping * dt), speed_limit,
                            counters)
    p = x_in[j] + dt * v
    capsule = tool[0]
    tool_radius = capsule.radius
    if tool_radius > 0.0:
        p, v = compute_tool_contact(p, v, m, dt, capsule, tool_radius, alpha, wrench, counters)
    x_out[j] = p
    v_out[j] = v


@wp.kernel
def compute_row_spread(base: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32),
                       stride: int, d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                       hd: wp.array(dtype=wp.vec3), hd_sum: wp.array(dtype=wp.vec3),
                       ho: wp.array(dtype=wp.vec3), ho_sum: wp.array(dtype=wp.vec3),
                       volume: wp.array(dtype=float), spread: wp.array(dtype=float)):
    """vol_i (sum_j |b_ij| + |b_ii|) [m^2]: the absolute row sum of phyxel i's operator
    (its gradient and scaled gradients of F, ``compute_row_weight_norm``), times its
    elastic volume."""
    i = wp.tid()
    total = compute_row_weight_norm(d_sum[i], hd_sum[i], ho_sum[i])
    for s in range(degree[i]):
        k = base[i] + s * stride
        total += compute_row_weight_norm(d[k], hd[k], ho[k])
    spread[i] = volume[i] * total


@wp.kernel
def compute_stiffness_bound(d: wp.array(dtype=wp.vec3), d_sum: wp.array(dtype=wp.vec3),
                            hd: wp.array(dtype=wp.vec3), hd_sum: wp.array(dtype=wp.vec3),
                            ho: wp.array(dtype=wp.vec3), ho_sum: wp.array(dtype=wp.vec3),
                            mass: wp.array(dtype=float), fixed: wp.array(dtype=wp.int32),
                            rev_base: wp.array(dtype=wp.int32),
                            rev_degree: wp.array(dtype=wp.int32), stride: int,
                            rev_edge: wp.array(dtype=wp.int32),
                            slot_owner: wp.array(dtype=wp.int32),
                            spread: wp.array(dtype=float), volume: wp.array(dtype=float),
                            bound: wp.array(dtype=float)):
    """Gershgorin bound of phyxel j's row of M^-1 K divided by the elastic modulus
    [1/(kg m)]: (1/m_j) times the sum, over the rows i that involve j, of |coefficients of j
    in row i| times row i's spread. Its maximum over the body bounds omega_max^2 / modulus."""
    j = wp.tid()
    if fixed[j] != 0:
        bound[j] = 0.0
        return
    total = compute_row_weight_norm(d_sum[j], hd_sum[j], ho_sum[j]) * spread[j]
    for s in range(rev_degree[j]):
        k = rev_edge[rev_base[j] + s * stride]
        total += compute_row_weight_norm(d[k], hd[k], ho[k]) * spread[slot_owner[k]]
    bound[j] = total / mass[j]
