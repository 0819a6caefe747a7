"""Warp kernels of the occlusion disks (§7.1-7.2), ray casts against a ``wp.Mesh`` BVH.

The disk of a phyxel pair (a, b), a < b, lies at the midpoint of the pair's occlusion origins,
perpendicular to it, of radius ``DISK_RADIUS`` times half the origins' distance; its s x s
samples are the centres of the cells of the square around it that fall inside the disk. A
sample is obscured when a cut triangle lies on either of its rays from the origins of ``a``
and ``b``. A phyxel's origin is its rest position, unless a cut passes closer than
``STANDOFF`` times its cell's edge (``compute_occlusion_origins``, against the cut being
cast: a pair's disk may sit a little differently for another cut). Within a cut the frame of
the disk depends only on (a, b), so the two edge slots of a pair (a's row and b's) see the
same samples. Row r of a pair's mask is one 32-bit word (bit c: sample (r, c) obscured), written
by one thread.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Disk radius as a fraction of half the pair's length: cones of half-angle atan(0.5) = 27°.
DISK_RADIUS = 0.5


@wp.func
def compute_disk_frame(pa: wp.vec3, pb: wp.vec3):
    """Centre [m], in-plane axes e1, e2 (unit) scaled by the disk radius [m]."""
    axis = pb - pa
    length = wp.length(axis)
    n = axis / wp.max(length, 1.0e-30)
    helper = wp.vec3(1.0, 0.0, 0.0)
    if wp.abs(n[1]) <= wp.abs(n[0]) and wp.abs(n[1]) <= wp.abs(n[2]):
        helper = wp.vec3(0.0, 1.0, 0.0)
    elif wp.abs(n[2]) < wp.abs(n[0]):
        helper = wp.vec3(0.0, 0.0, 1.0)
    e1 = wp.normalize(wp.cross(n, helper))
    e2 = wp.cross(n, e1)
    radius = DISK_RADIUS * 0.5 * length
    return 0.5 * (pa + pb), radius * e1, radius * e2


#: A disk ray runs from its phyxel to the sample and this fraction of its length beyond, so
#: a cut through the disk's own plane (midway between a lattice's phyxels) hides it for sure.
RAY_OVERSHOOT = 1.0e-3


@wp.func
def ray_blocked(mesh: wp.uint64, start: wp.vec3, end: wp.vec3, overshoot: float):
    """Whether a triangle of ``mesh`` crosses the segment from ``start`` to ``end``,
    lengthened by ``overshoot`` times its length."""
    seg = end - start
    length = wp.length(seg)
    if length <= 0.0:
        return False
    query = wp.mesh_query_ray(mesh, start, seg / length, length * (1.0 + overshoot))
    return query.result


#: A phyxel's pairs are seen from at least this many of its cell's edges off a cut
#: (``compute_occlusion_origins``): ten times the cut's nudge (``OCCLUSION_NUDGE``), so the
#: side is never in doubt, and small, so that it moves only the phyxels a cut all but meets.
STANDOFF = 0.01


@wp.kernel
def compute_occlusion_origins(mesh: wp.uint64, rest: wp.array(dtype=wp.vec3),
                              cell: wp.array(dtype=float), standoff: float,
                              origins: wp.array(dtype=wp.vec3)):
    """Where phyxel i's pairs are seen from against the cut triangles of ``mesh`` [m] (N,)
    vec3: its rest position, or, where a cut passes closer than ``standoff`` times its cell
    edge c_i [m], that far off the cut along the nearest triangle's normal, on its own side
    (the side the cut's nudge leaves its centre on): p + (standoff c_i - d) n, d the distance
    to the nearest cut point.

    A phyxel on a cut (a lattice plane, which a cut along it meets) would see every pair
    that the cut separates cross it at the phyxel itself, where the disk's cones shrink to a
    point: which of its pairs cross above the cut's front (an edge of the cut through the
    phyxel, e.g. a slit ending on a row) would turn on the nudge's rounding alone, and the
    nudge leaves them all uncut. Seen from a point just off the cut, a pair crosses it a
    little way along, as the pairs of a phyxel beside the cut do: those rising past the
    front are cut, those along it half, those below it not. The move is continuous (zero at
    the standoff) and leaves phyxels farther off as they were."""
    i = wp.tid()
    p = rest[i]
    reach = standoff * cell[i]
    origins[i] = p
    query = wp.mesh_query_point_no_sign(mesh, p, reach)
    if query.result:
        nearest = wp.mesh_eval_position(mesh, query.face, query.u, query.v)
        off = p - nearest
        gap = wp.length(off)
        if gap < reach:
            normal = wp.mesh_eval_face_normal(mesh, query.face)
            side = wp.sign(wp.dot(off, normal))
            origins[i] = p + (side * (reach - gap)) * normal


@wp.func
def box_touches_mesh(mesh: wp.uint64, lower: wp.vec3, upper: wp.vec3):
    query = wp.mesh_query_aabb(mesh, lower, upper)
    face = int(0)
    return wp.mesh_query_aabb_next(query, face)


@wp.kernel
def find_touched_pairs(mesh: wp.uint64, rest: wp.array(dtype=wp.vec3),
                       radii: wp.array(dtype=float), base: wp.array(dtype=wp.int32),
                       degree: wp.array(dtype=wp.int32), stride: int,
                       neighbours: wp.array(dtype=wp.int32), twin_slot: wp.array(dtype=wp.int32),
                       capacity: int, mask_of_slot: wp.array(dtype=wp.int32),
                       counts: wp.array(dtype=wp.int32), touched_slot: wp.array(dtype=wp.int32),
                       touched_owner: wp.array(dtype=wp.int32)):
    """Edge slots whose pair's cones may meet the new triangles (bounding boxes overlap).

    Each gets a mask row block if it has none (``counts[0]`` masks in use; indices past the
    host's current capacity are fine, the host grows the masks before the casts) and is listed
    in ``touched_*`` up to ``capacity`` entries (``counts[1]`` counts them all). A pair listed
    both ways (``twin_slot``) is listed once, by its lower phyxel, and its two slots share the
    mask: its disk is the same either way. The higher one's row touches it too, as the pair's
    box lies inside that row's reach.
    """
    i = wp.tid()
    p = rest[i]
    reach = (1.0 + 0.5 * DISK_RADIUS) * radii[i]
    if not box_touches_mesh(mesh, p - wp.vec3(reach), p + wp.vec3(reach)):
        return
    for s in range(degree[i]):
        k = base[i] + s * stride
        j = neighbours[k]
        twin = twin_slot[k]
        q = rest[j]
        pad = wp.vec3(0.5 * DISK_RADIUS * wp.length(q - p))
        if (twin < 0 or i < j) and box_touches_mesh(mesh, wp.min(p, q) - pad,
                                                    wp.max(p, q) + pad):
            if mask_of_slot[k] < 0:
                m = wp.atomic_add(counts, 0, 1)
                mask_of_slot[k] = m
                if twin >= 0:
                    mask_of_slot[twin] = m
            t = wp.atomic_add(counts, 1, 1)
            if t < capacity:
                touched_slot[t] = k
                touched_owner[t] = i


@wp.kernel
def cast_disk_rays(mesh: wp.uint64, origins: wp.array(dtype=wp.vec3),
                   neighbours: wp.array(dtype=wp.int32), touched_slot: wp.array(dtype=wp.int32),
                   touched_owner: wp.array(dtype=wp.int32), mask_of_slot: wp.array(dtype=wp.int32),
                   samples: int, masks: wp.array2d(dtype=wp.int32)):
    """Thread (t, r): row r of touched pair t; sets the bits of newly obscured samples, the
    rays cast from the phyxels' ``origins`` [m] (``compute_occlusion_origins``)."""
    t, r = wp.tid()
    k = touched_slot[t]
    i = touched_owner[t]
    j = neighbours[k]
    a = wp.min(i, j)
    b = wp.max(i, j)
    pa = origins[a]
    pb = origins[b]
    centre, e1, e2 = compute_disk_frame(pa, pb)
    m = mask_of_slot[k]
    bits = masks[m, r]
    v = 2.0 * (float(r) + 0.5) / float(samples) - 1.0
    for c in range(samples):
        u = 2.0 * (float(c) + 0.5) / float(samples) - 1.0
        bit = 1 << c
        if u * u + v * v <= 1.0 and (bits & bit) == 0:
            point = centre + u * e1 + v * e2
            if (ray_blocked(mesh, pa, point, RAY_OVERSHOOT)
                    or ray_blocked(mesh, pb, point, RAY_OVERSHOOT)):
                bits = bits | bit
    masks[m, r] = bits


@wp.kernel
def weigh_touched_pairs(touched_slot: wp.array(dtype=wp.int32),
                        touched_owner: wp.array(dtype=wp.int32),
                        neighbours: wp.array(dtype=wp.int32), twin_slot: wp.array(dtype=wp.int32),
                        mask_of_slot: wp.array(dtype=wp.int32), masks: wp.array2d(dtype=wp.int32),
                        samples: int, disk_samples: int, pair_weights: wp.array(dtype=float),
                        changed: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32)):
    """w' = 1 - obscured / n for each touched pair, in its slot and its twin's, unless the
    pair's weight is lower already: a weight never rises (a bond torn, ``meshless.tearing``,
    stays at 0 when a later cut's disk finds part of it visible); flags the rows of both
    phyxels as changed (``counts[2]`` rows newly flagged, ``counts[3]`` slots that reached
    weight 0)."""
    t = wp.tid()
    k = touched_slot[t]
    m = mask_of_slot[k]
    obscured = int(0)
    for r in range(samples):
        obscured += int(wp.bit_count(masks[m, r]))
    weight = 1.0 - float(obscured) / float(disk_samples)
    if weight < pair_weights[k]:
        pair_weights[k] = weight
        if weight <= 0.0:
            wp.atomic_add(counts, 3, 1)
        if wp.atomic_exch(changed, touched_owner[t], 1) == 0:
            wp.atomic_add(counts, 2, 1)
        twin = twin_slot[k]
        if twin >= 0:
            pair_weights[twin] = weight
            if weight <= 0.0:
                wp.atomic_add(counts, 3, 1)
            if wp.atomic_exch(changed, neighbours[k], 1) == 0:
                wp.atomic_add(counts, 2, 1)
